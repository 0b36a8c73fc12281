"""The simplified ODE of Appendix F.9: the Appendix C bicycle model without aerodynamic loads,
load transfer, Pacejka nonlinearity and friction-ellipse coupling.

Same state, control, API and integrator as `pia.dynamics.ode`, and like it written on the fast
layer (`_bicycle.py`); it has no spec module of its own yet: read it as `ode_spec.py` with
the changes below. What changes (reference/ode.md):
- normal loads are the static C.3 loads only (no downforce); the full model has no load
  transfer either, so "no load transfer" needs no change;
- lateral tyres are linear: F_y = F_z * C_alpha * alpha with the per-unit-load cornering
  stiffness C_alpha = B C D (the slope of the C.4 Magic Formula at zero slip; with E inside
  the sine the slope is B C D whatever E is): front 24.63 /rad, rear 26.72 /rad for F3;
- each axis is limited independently (no C.7 coupling): |F_y| <= D F_z, F_x within the C.6
  pure-longitudinal capacities. The lateral clip keeps a linear tyre from producing
  unbounded grip at large slip (our choice).
- aerodynamic drag (C.6) is kept: it is a longitudinal force, not a load, and without it the
  car has no top speed (the C.5 rpm clip does not cut torque at the limiter).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from pia.dynamics._bicycle import (
    AxleForces,
    BicycleDynamics,
    capacity_clip,
    derivatives_api,
    longitudinal_forces,
    rigid_body,
    slip_angles,
    step_api,
)
from pia.dynamics._car import CarConstants, Controls, axle_column
from pia.params import CarParams, Pacejka


def cornering_stiffness(tire: Pacejka) -> float:
    """Per-unit-load cornering stiffness, 1/rad: d(F_y/F_z)/d(alpha) of C.4 at alpha = 0."""
    return tire.B * tire.C * tire.D


def linear_tire(
    alpha_rad: np.ndarray, fz_n: np.ndarray, tire: Pacejka, grip: np.ndarray
) -> np.ndarray:
    """F_y = F_z grip (S_v + B C D (alpha + S_h)), clipped to +-D grip F_z, for one tyre. N."""
    alpha_rad = np.asarray(alpha_rad, dtype=np.float64)
    t = linear_columns((tire,), alpha_rad.ndim)
    grip = np.asarray(grip, dtype=np.float64)
    return linear_tires(alpha_rad[None], fz_n, t, grip, tire.D * grip)[0]


class LinearColumns(NamedTuple):
    """Per-axle (A, 1, ...) columns of the linear law: slope B C D, S_h, S_v, peak D."""

    stiffness: np.ndarray
    Sh: np.ndarray
    Sv: np.ndarray
    D: np.ndarray


@functools.lru_cache(maxsize=256)
def linear_columns(tires: tuple[Pacejka, ...], batch_ndim: int) -> LinearColumns:
    shape = (len(tires),) + (1,) * batch_ndim
    return LinearColumns(
        *(
            np.array(v, dtype=np.float64).reshape(shape)
            for v in (
                [cornering_stiffness(t) for t in tires],
                [t.Sh for t in tires],
                [t.Sv for t in tires],
                [t.D for t in tires],
            )
        )
    )


def linear_tires(
    alpha_rad: np.ndarray, fz_n: np.ndarray, t: LinearColumns, grip: np.ndarray, peak: np.ndarray
) -> np.ndarray:
    """Axle-stacked linear tyres: F_z grip (S_v + B C D (alpha + S_h)) clipped to +-peak F_z,
    peak = D grip: grip scales the whole law as it scales D in C.4. N."""
    fy = (fz_n * grip) * (t.Sv + t.stiffness * (alpha_rad + t.Sh))
    cap = peak * fz_n
    return np.minimum(np.maximum(fy, -cap), cap)


def forces(xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
    """Axle forces of the simplified model at the field-first state xt (6, ...)."""
    vx = xt[3]
    slip = slip_angles(xt, c, k)  # C.2
    # C.3 static part only (F.9: no aero loads)
    fz = np.broadcast_to(axle_column((k.fz_front_static_n, k.fz_rear_static_n), vx.ndim),
                         (2,) + vx.shape)  # fmt: skip
    tyres = linear_columns((k.tire_front, k.tire_rear), vx.ndim)
    fy = linear_tires(slip.alpha_rad, fz, tyres, c.grip, c.peak)
    lon = longitudinal_forces(vx, c, k)  # C.5, C.6
    fx = capacity_clip(lon.fx_n, c.long_cap * fz)  # C.6 limits, no C.7 coupling
    return AxleForces(slip, fz, lon.drag_n, fx, fy, c.peak[0] * fz[0])


def _derivatives(xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
    f = forces(xt, c, k)
    return rigid_body(xt, c, k, f.drag_n, f.fx_n, f.fy_n, f.slip.dynamic_weight)


def derivatives(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
    """xdot of the simplified model; arguments, shapes and errors as `ode.derivatives`."""
    return derivatives_api(_derivatives, x, u, params, grip)


def step(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
    """One 25 Hz control period (two 20 ms RK4 substeps) of the simplified model."""
    return step_api(_derivatives, x, u, params, grip)


class SimplifiedOdeDynamics(BicycleDynamics):
    """The F.9 simplified ODE behind the Dynamics protocol (registry name "ode_simplified")."""

    name = "ode_simplified"

    def _forces(self, xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
        return forces(xt, c, k)

    def _derivatives(self, xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
        return _derivatives(xt, c, k)
