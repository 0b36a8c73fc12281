"""Curvature-limited speed profile with braking look-ahead, on the racing line's 1 m grid.

Used by the reference driver (target speed) and by the random start (a feasible speed).
A point-mass estimate with aerodynamic downforce (Appendix C.3): lateral capacity
mu (m g + 1/2 rho C_L S v^2) = m v^2 |k|  gives  v^2 = mu g / (|k| - mu c),  c = rho C_L S / 2m.
"""

from __future__ import annotations

import numpy as np

from pia.params import F3, CarParams


def downforce_per_mass(params: CarParams = F3) -> float:
    """c = rho C_L S / (2 m), 1/m: downforce per unit mass per v^2 (Appendix C.3, Table 4)."""
    return (
        0.5
        * params.air_density_kgpm3
        * params.downforce_coeff
        * params.ref_area_m2
        / (params.mass_kg)
    )


def cornering_speed(
    curvature_1pm: np.ndarray, mu: float, v_max_mps: float, params: CarParams = F3
) -> np.ndarray:
    """Steady-state cornering speed limit (M,) m/s, capped at `v_max_mps`."""
    c = downforce_per_mass(params)
    k = np.abs(curvature_1pm)
    denom = k - mu * c
    with np.errstate(divide="ignore"):
        v2 = np.where(denom > 0, mu * params.gravity_mps2 / np.maximum(denom, 1e-12), np.inf)
    return np.minimum(np.sqrt(v2), v_max_mps)


def braking_profile(
    v_limit_mps: np.ndarray, ds_m: float, mu_brake: float, params: CarParams = F3
) -> np.ndarray:
    """Speed profile (M,) on a closed loop: no point faster than allows braking, at
    deceleration mu_brake (g + c v^2) (capped by the brakes' force, Table 3), down to every
    later limit. Two backward sweeps close the loop. Runs once per track (not a hot path)."""
    c = downforce_per_mass(params)
    a_cap = (params.brake_front_n + params.brake_rear_n) / params.mass_kg
    v = [float(x) for x in v_limit_mps]
    m = len(v)
    g = params.gravity_mps2
    for _ in range(2):
        for i in range(m - 1, -1, -1):
            v_next = v[(i + 1) % m]
            decel = min(mu_brake * (g + c * v_next**2), a_cap)
            v[i] = min(v[i], (v_next**2 + 2.0 * decel * ds_m) ** 0.5)
    return np.array(v)


def reference_speed(
    curvature_1pm: np.ndarray,
    ds_m: float,
    mu: float,
    mu_brake: float,
    v_max_mps: float,
    params: CarParams = F3,
    smooth_m: float = 10.0,
) -> np.ndarray:
    """The racing line's target speed (M,): cornering limit of the curvature (its running
    maximum over `smooth_m`, conservative against noise of the discrete line), then braking
    look-ahead."""
    k = np.abs(np.asarray(curvature_1pm, dtype=np.float64))
    w = max(1, int(round(smooth_m / ds_m)))
    if w > 1:
        padded = np.concatenate([k[-(w // 2) :], k, k[: w - 1 - w // 2]])
        k = np.lib.stride_tricks.sliding_window_view(padded, w).max(axis=1)
    return braking_profile(cornering_speed(k, mu, v_max_mps, params), ds_m, mu_brake, params)
