"""Per-wheel combined-slip tyre of the target simulator (Magic Formula, load sensitive).

Written once over an array namespace `xp` (numpy or jax.numpy) so the NumPy reference and
the jitted fast path share one formula (ARCHITECTURE.md: no second copy of a formula).
Sign convention as the ODE (reference/ode.md): a positive slip angle gives a positive
(leftward) lateral force; a positive slip ratio (wheel faster than the road) a forward force.
"""

from __future__ import annotations

from typing import NamedTuple

from pia.dynamics.target.params import TargetParams


class TireForces(NamedTuple):
    """Forces of each wheel in its own frame, all (N, 4), N (mz_align in N m)."""

    fx_n: object
    """Longitudinal force (forward positive)."""
    fy_n: object
    """Lateral force (leftward positive)."""
    slope_n: object
    """Upper bound of dFx/dkappa (the linear slip stiffness, combined-slip weighted): makes
    the wheel-speed update semi-implicit (model.py)."""
    align_nm: object
    """Aligning moment t(alpha) F_y, N m, sign of F_y: the steering force-feedback source."""


def magic_formula(xp, slip, b, c, e):
    """sin(C atan(B s - E (B s - atan(B s)))): the normalised MF curve (Pacejka 2006, 4.3.2)."""
    bs = b * slip
    return xp.sin(c * xp.arctan(bs - e * (bs - xp.arctan(bs))))


def friction(xp, mu0: float, fz_n, fz0_n, grip, tp: TargetParams):
    """Load-sensitive friction mu0 (1 + p_D2 dfz) grip (MF p_Dx1/p_Dy1, p_Dx2/p_Dy2), floored at
    30 % of mu0 so an extreme load can never make friction negative."""
    dfz = (fz_n - fz0_n) / fz0_n
    return mu0 * grip * xp.maximum(1.0 + tp.tire_mu_load_sens * dfz, 0.3)


def tire_forces(xp, kappa, alpha_rad, fz_n, fz0_n, grip, tp: TargetParams) -> TireForces:
    """Combined-slip forces of N x 4 wheels.

    Args:
        kappa: (N, 4) longitudinal slip ratio, -.
        alpha_rad: (N, 4) relaxed slip angle, rad.
        fz_n: (N, 4) normal loads, N, >= 0.
        fz0_n: (4,) nominal load of each wheel's tyre, N.
        grip: (N, 1) surface grip multiplier on friction (Appendix B.2), -.
    Pure slip: F_x0 = mu_x F_z MF(kappa; B_x, C_x, E_x), F_y0 = mu_y F_z MF(alpha; B_y, C_y, E_y)
    with B = (C_F / F_z) / (C mu), so the slip stiffness C_F is set by the carcass and the
    friction only sets the peak (lower grip saturates earlier). Cornering stiffness
    C_Fa = p_Ky1 F_z0 sin(2 atan(F_z / (p_Ky2 F_z0))) (MF 5.2, saturating with load).
    Combined slip: the MF cosine weightings with constant B (Pacejka 2006, eq. 4.E54/4.E62):
    F_x = F_x0 cos(atan(B_xa alpha)), F_y = F_y0 cos(atan(B_yk kappa)).
    """
    mu_x = friction(xp, tp.tire_mu_x, fz_n, fz0_n, grip, tp)
    mu_y = friction(xp, tp.tire_mu_y, fz_n, fz0_n, grip, tp)
    fz_rel = xp.maximum(fz_n, 1.0) / fz0_n
    ky_per_load = (
        tp.tire_cornering_stiffness
        * xp.sin(2.0 * xp.arctan(fz_rel * (1.0 / tp.tire_cornering_load)))
        / fz_rel
    )  # C_Fa / F_z, 1/rad
    b_x = tp.tire_slip_stiffness / (tp.tire_shape_x * mu_x)
    b_y = ky_per_load / (tp.tire_shape_y * mu_y)
    fx0 = mu_x * fz_n * magic_formula(xp, kappa, b_x, tp.tire_shape_x, tp.tire_curv_x)
    fy0 = mu_y * fz_n * magic_formula(xp, alpha_rad, b_y, tp.tire_shape_y, tp.tire_curv_y)
    ba = tp.tire_comb_x * alpha_rad
    bk = tp.tire_comb_y * kappa
    g_xa = 1.0 / xp.sqrt(1.0 + ba * ba)  # cos(atan(B_xa alpha))
    g_yk = 1.0 / xp.sqrt(1.0 + bk * bk)  # cos(atan(B_yk kappa))
    fy = fy0 * g_yk
    trail_m = tp.tire_trail_m * xp.cos(1.2 * xp.arctan(tp.tire_trail_b * alpha_rad))
    return TireForces(
        fx_n=fx0 * g_xa,
        fy_n=fy,
        slope_n=tp.tire_slip_stiffness * fz_n * g_xa,
        align_nm=trail_m * fy,
    )
