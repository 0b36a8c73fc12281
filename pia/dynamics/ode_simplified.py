"""The simplified ODE of Appendix F.9: the Appendix C bicycle model without aerodynamic loads,
load transfer, Pacejka nonlinearity and friction-ellipse coupling.

Same state, control, API and integrator as `pia.dynamics.ode`. What changes (reference/ode.md):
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

import numpy as np

from pia.dynamics._bicycle import (
    AxleForces,
    BicycleDynamics,
    CarConstants,
    Controls,
    derivatives_api,
    longitudinal_forces,
    rigid_body,
    slip_angles,
    step_api,
)
from pia.params import CarParams, Pacejka


def cornering_stiffness(tire: Pacejka) -> float:
    """Per-unit-load cornering stiffness, 1/rad: d(F_y/F_z)/d(alpha) of C.4 at alpha = 0."""
    return tire.B * tire.C * tire.D


def linear_tire(
    alpha_rad: np.ndarray, fz_n: np.ndarray, tire: Pacejka, grip: np.ndarray
) -> np.ndarray:
    """F_y = F_z grip (S_v + B C D (alpha + S_h)), clipped to +-D grip F_z. N.

    grip scales the whole linear law (the slope B C D holds D) as it scales D in C.4.
    """
    peak = (tire.D * fz_n) * grip
    fy = (fz_n * grip) * (tire.Sv + cornering_stiffness(tire) * (alpha_rad + tire.Sh))
    return np.minimum(np.maximum(fy, -peak), peak)


def forces(xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
    """Axle forces of the simplified model at the field-first state xt (6, ...)."""
    vx = xt[3]
    slip = slip_angles(xt, c, k)  # C.2
    shape = vx.shape
    fz_f = np.full(shape, k.fz_front_static_n)  # C.3 static part only (F.9: no aero loads)
    fz_r = np.full(shape, k.fz_rear_static_n)
    fy_f = linear_tire(slip.alpha_front_rad, fz_f, k.tire_front, c.grip)
    fy_r = linear_tire(slip.alpha_rear_rad, fz_r, k.tire_rear, c.grip)
    lon = longitudinal_forces(vx, c, k)  # C.5, C.6
    cap_xf = c.long_cap_front * fz_f
    cap_xr = c.long_cap_rear * fz_r
    fx_f = np.minimum(np.maximum(lon.fx_front_n, -cap_xf), cap_xf)
    fx_r = np.minimum(np.maximum(lon.fx_rear_n, -cap_xr), cap_xr)
    cap_yf = c.peak_front * fz_f
    return AxleForces(slip, fz_f, fz_r, lon.drag_n, fx_f, fy_f, fx_r, fy_r, cap_yf)


def _derivatives(xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
    f = forces(xt, c, k)
    return rigid_body(
        xt, c, k, f.drag_n, f.fx_front_n, f.fy_front_n, f.fx_rear_n, f.fy_rear_n,
        f.slip.dynamic_weight,
    )  # fmt: skip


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
