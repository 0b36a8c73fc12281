"""The full vehicle ODE of Appendix C, fast layer: a 6-state, 4-input rear-drive bicycle model.

The spec is pia/dynamics/ode_spec.py (C.1 -> C.7 as the paper writes them, plain NumPy);
read that one beside the paper. This module and the two it builds on (`_bicycle.py`: C.1,
C.2, C.5, C.6, RK4, the Dynamics class shared with F.9; `_car.py`: inputs, checks, per-car
constants) compute the same numbers 1.3-1.6x faster: front and rear axle as one (2, ...)
stack, the state field-first, per-period control products folded once, in-place row writes,
Table 5 by grid arithmetic, and terms that are exactly zero skipped (E, S_h, S_v where the
tyre has none; the low-speed blend when every car is above 3 m/s). tests/test_ode_spec.py
holds it equal to the spec equation by equation at a stated tolerance (rounding only); where
they disagree beyond it, the spec is right. The environment runs this layer (registry name
"ode"); `ode_spec.SpecOdeDynamics` runs the spec behind the same protocol.

State x = [X, Y, psi, vx, vy, r] (m, m, rad, m/s, m/s, rad/s; body-frame velocities, vy
positive to the left); control u = [delta_cmd, D, B, G] (steering-wheel angle rad, throttle
and brake in [0, 1], gear 1..6). `step` advances one 25 Hz control period with two 20 ms RK4
substeps, control held. Everything is float64 NumPy, batched over any leading axes.
reference/ode.md maps each equation and parameter to both layers and lists every decision
taken where the appendix is ambiguous (slip signs, E inside the sine, low-speed
regularisation, ...).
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
    prepare,
    rigid_body,
    rpm_at_speed,
    slip_angles,
    step_api,
)
from pia.dynamics._car import (
    LOW_SPEED,
    RPM_PER_RADPS,
    CarConstants,
    Controls,
    axle_column,
    car_constants,
)
from pia.params import F3, CarParams, Pacejka


def engine_rpm(vx_mps: np.ndarray, gear: np.ndarray, params: CarParams | None = None) -> np.ndarray:
    """C.5 engine speed, rpm, of cars at forward speed vx_mps in gear 1..6 (rounded, clipped)."""
    k = car_constants(F3 if params is None else params)
    g = np.clip(np.rint(np.asarray(gear, dtype=np.float64)), 1, len(k.gear_ratios))
    tau = k.gear_ratios[g.astype(np.int64) - 1] * k.final_drive
    return rpm_at_speed(
        np.asarray(vx_mps, dtype=np.float64), tau * (RPM_PER_RADPS / k.wheel_radius_m), k
    )


def normal_loads(vx_mps: np.ndarray, k: CarConstants, batch_ndim: int) -> np.ndarray:
    """C.3: static axle loads plus quadratic downforce split eta / (1 - eta), floored at 0.

    Returns (2, ...) [F_zf, F_zr], N.
    """
    static = axle_column((k.fz_front_static_n, k.fz_rear_static_n), batch_ndim)
    aero = axle_column((k.downforce_front, k.downforce_rear), batch_ndim)
    fz = aero * (vx_mps * vx_mps)
    fz += static
    return np.maximum(fz, 0.0, out=fz)


class TyreColumns(NamedTuple):
    """Magic Formula coefficients of several axles as (A, 1, ...) columns that broadcast
    against axle-stacked slips (A, *batch); flags skip the terms that are zero."""

    B: np.ndarray
    C: np.ndarray
    E: np.ndarray
    Sh: np.ndarray
    Sv: np.ndarray
    e_rows: slice | None
    """Rows (axles) with E != 0, None if none: the E term is computed only there."""
    has_sh: bool
    has_sv: bool


@functools.lru_cache(maxsize=256)
def tyre_columns(tires: tuple[Pacejka, ...], batch_ndim: int) -> TyreColumns:
    shape = (len(tires),) + (1,) * batch_ndim

    def col(name: str) -> np.ndarray:
        return np.array([getattr(t, name) for t in tires], dtype=np.float64).reshape(shape)

    E, Sh, Sv = col("E"), col("Sh"), col("Sv")
    nz = np.flatnonzero(E.ravel())
    if nz.size == 0:
        e_rows = None
    elif nz.size == nz[-1] - nz[0] + 1:  # a contiguous run of axles
        e_rows = slice(int(nz[0]), int(nz[-1]) + 1)
    else:
        e_rows = slice(None)
    return TyreColumns(col("B"), col("C"), E, Sh, Sv, e_rows, bool(Sh.any()), bool(Sv.any()))


def pacejka(alpha_rad: np.ndarray, t: TyreColumns, peak: np.ndarray) -> np.ndarray:
    """C.4 per unit load: S_v + D sin(C atan(phi - E (phi - atan phi))), phi = B (alpha + S_h).

    E sits inside the sine (issue convention; the appendix's E outside grows without bound
    for the rear E = -0.5). `peak` is D times the grip multiplier. Axle-stacked arrays.
    """
    phi = t.B * (alpha_rad + t.Sh) if t.has_sh else t.B * alpha_rad
    if t.e_rows is not None:
        p = phi[t.e_rows]
        phi[t.e_rows] = p - t.E[t.e_rows] * (p - np.arctan(p))
    mf = peak * np.sin(t.C * np.arctan(phi))
    return mf + t.Sv if t.has_sv else mf


def magic_formula(alpha_rad: np.ndarray, tire: Pacejka, grip: float | np.ndarray) -> np.ndarray:
    """C.4 per unit load for one tyre (see `pacejka`), grip broadcastable to alpha's shape;
    same signature as `ode_spec.magic_formula`."""
    alpha_rad = np.asarray(alpha_rad, dtype=np.float64)
    peak = tire.D * np.asarray(grip, dtype=np.float64)
    return pacejka(alpha_rad[None], tyre_columns((tire,), alpha_rad.ndim), peak[None])[0]


def friction_ellipse(
    fx_n: np.ndarray, fy_n: np.ndarray, fx_cap_n: np.ndarray, fy_cap_n: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """C.7: if k_x^2 + k_y^2 > 1 (k = F / (capacity + eps)), scale (F_x, F_y) onto the ellipse."""
    eps = LOW_SPEED.eps_n
    kx = fx_n / (fx_cap_n + eps)
    ky = fy_n / (fy_cap_n + eps)
    norm2 = kx * kx + ky * ky
    scale = 1.0 / np.sqrt(np.maximum(norm2, 1.0))  # 1 inside the ellipse
    return scale * fx_n, scale * fy_n


def forces(xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
    """Axle forces of the full model (C.2-C.7) at the field-first state xt (6, ...).
    Front and rear axle are computed together as (2, ...) stacks."""
    vx = xt[3]
    slip = slip_angles(xt, c, k)  # C.2
    fz = normal_loads(vx, k, vx.ndim)  # C.3
    tyres = tyre_columns((k.tire_front, k.tire_rear), vx.ndim)
    fy = fz * pacejka(slip.alpha_rad, tyres, c.peak)  # C.4
    lon = longitudinal_forces(vx, c, k)  # C.5, C.6
    cap_x = c.long_cap * fz
    fx = capacity_clip(lon.fx_n, cap_x)  # C.6 limits
    cap_y = c.peak * fz
    fx, fy = friction_ellipse(fx, fy, cap_x, cap_y)  # C.7
    return AxleForces(slip, fz, lon.drag_n, fx, fy, cap_y[0])


def _derivatives(xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
    f = forces(xt, c, k)
    return rigid_body(xt, c, k, f.drag_n, f.fx_n, f.fy_n, f.slip.dynamic_weight)


def derivatives(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
    """xdot = f(x, u) of Appendix C.

    Args:
        x: (..., 6) state [X_m, Y_m, psi_rad, vx_mps, vy_mps, r_radps].
        u: (..., 4) control [delta_cmd_rad (steering wheel), throttle, brake, gear].
        params: the car; None means pia.params.F3.
        grip: surface grip multiplier, scalar or broadcastable to the batch shape.
    Returns:
        (..., 6) time derivative, SI units per second.
    Raises:
        ValueError: malformed shapes, NaN/inf in a named state or control field, bad grip.
    """
    return derivatives_api(_derivatives, x, u, params, grip)


def step(
    x: np.ndarray, u: np.ndarray, params: CarParams | None = None, grip: float | np.ndarray = 1.0
) -> np.ndarray:
    """x after one 25 Hz control period (two RK4 substeps of 20 ms, u held). Shapes as
    `derivatives`; returns a new (..., 6) float64 array."""
    return step_api(_derivatives, x, u, params, grip)


JAX_MIN_BATCH = 64
"""Batches of at least this many cars step in JAX (`OdeDynamics.step`): pia.dynamics.ode_jax,
the same equations jitted in float64, equal to the NumPy path to ~1e-13 m and m/s per step
(tests/test_ode_jax.py). bench/bench_ode.py measures both in one run (2-core AMD EPYC VM,
idle: JAX 2.25x NumPy's car-steps/s at 64 cars, 1.25x at 4096, where XLA uses both cores;
on one core 1.79x and 1.03x; reference/benchmarks.md). Smaller batches stay in NumPy: each
new batch shape costs JAX a compilation (~1-4 s), which a few-car caller never earns back,
and the env's cars up to 8 run the fused step (pia/env/fused_step.py) anyway."""


class OdeDynamics(BicycleDynamics):
    """The full Appendix C ODE behind the Dynamics protocol (registry name "ode"), fast layer;
    `ode_spec.SpecOdeDynamics` is the same model on the spec. `step` of JAX_MIN_BATCH cars
    or more runs the JAX transcription (set `jax_min_batch = None` on an instance for NumPy
    at every size)."""

    name = "ode"
    jax_min_batch: int | None = JAX_MIN_BATCH

    def step(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> np.ndarray:
        n = self.jax_min_batch
        if n is None or np.ndim(state) != 2 or np.shape(state)[0] < n:
            return super().step(state, control, grip)
        from pia.dynamics import ode_jax

        prepare(state, control, self.params, grip)  # the NumPy path's checks and messages
        grips = np.broadcast_to(np.asarray(grip, np.float64), np.shape(state)[:1])
        # a writable array of its own, as the NumPy path returns (JAX's host view is read-only)
        return np.array(ode_jax.step(self._jax_params, state, control, grips))

    @functools.cached_property
    def _jax_params(self):
        """This car's OdeParams, converted once per instance."""
        return self.jax_model()

    def _forces(self, xt: np.ndarray, c: Controls, k: CarConstants) -> AxleForces:
        return forces(xt, c, k)

    def _derivatives(self, xt: np.ndarray, c: Controls, k: CarConstants) -> np.ndarray:
        return _derivatives(xt, c, k)

    def jax_model(self):
        """This car's parameters for the JAX transcription (pia.dynamics.ode_jax.OdeParams):
        the env's fused step (pia/env/fused_step.py) runs this model in JAX."""
        from pia.dynamics import ode_jax

        return ode_jax.from_car(self.params)
