"""Minimum-curvature racing line: a box-constrained QP on lateral offsets, solved in NumPy.

Method (reference/tracks.md, "Racing line"): sample the centerline every `spacing_m`
(points C_i, left normals N_i) and move each point along its normal, P_i = C_i + a_i N_i.
The curvature of the line is approximated by the second difference of its points,
kappa_i ~ |P_{i+1} - 2 P_i + P_{i-1}| / h^2 (chords kept at the centerline's h), so the
summed squared curvature is the quadratic J(a) = |A a + b|^2 / 2 with a cyclic pentadiagonal
Hessian: A applies the second difference to a_i N_i and b is the second difference of C.
This is the linearisation of Braghin et al. (2008) and TUMFTM's `opt_min_curv` (Heilmeier
et al. 2020), with finite differences instead of splines. The offsets are bounded by the
borders less a margin (half the car plus a safety distance): -w_right + m <= a <= w_left - m.
The QP is solved by a primal-dual active-set method (Hintermueller, Ito & Kunisch 2002),
each iteration one banded Cholesky solve.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from pia.track.curves import ClosedCurve


@dataclass(frozen=True)
class RacelineConfig:
    """How the minimum-curvature racing line is computed."""

    spacing_m: float = 5.0
    """Distance between optimisation points along the centerline (TUMFTM uses 3-5 m)."""
    car_width_m: float = 1.85
    """Width of the car (an F3 car is about 1.85 m wide; not in Tables 3-5)."""
    safety_m: float = 0.5
    """Extra distance kept from each border beyond half the car width."""
    max_iterations: int = 12
    """Cap on active-set iterations per level (coarse and fine); the iterate is then
    clipped to the bounds. More iterations move the line little (reference/tracks.md)."""

    @property
    def margin_m(self) -> float:
        """Distance of the line's centre from the border: half the car plus safety."""
        return 0.5 * self.car_width_m + self.safety_m


def curvature_qp(c_xy: np.ndarray, n_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hessian (M, M) and linear term (M,) of 1/2 sum_i |P_{i+1} - 2 P_i + P_{i-1}|^2 with
    P_i = C_i + a_i N_i (cyclic, dense storage; the matrix is pentadiagonal)."""
    m = c_xy.shape[0]
    b = np.roll(c_xy, -1, axis=0) - 2.0 * c_xy + np.roll(c_xy, 1, axis=0)  # (M, 2)
    idx = np.arange(m)
    cols = np.stack([(idx - 1) % m, idx, (idx + 1) % m], axis=1)  # (M, 3) points of row i
    coef = np.array([1.0, -2.0, 1.0])
    hess = np.zeros((m, m))
    grad = np.zeros(m)
    for p in range(3):
        np.add.at(grad, cols[:, p], coef[p] * np.sum(n_xy[cols[:, p]] * b, axis=1))
        for q in range(3):
            dot = np.sum(n_xy[cols[:, p]] * n_xy[cols[:, q]], axis=1)
            np.add.at(hess, (cols[:, p], cols[:, q]), coef[p] * coef[q] * dot)
    return hess, grad


def fold_order(m: int) -> np.ndarray:
    """Position of each loop index in the order 0, m-1, 1, m-2, ...: cyclic neighbours within
    2 steps end up within 4 places, so a cyclic pentadiagonal matrix becomes banded (b = 4)."""
    k = np.arange(m)
    return np.where(k <= (m - 1) // 2, 2 * k, 2 * (m - k) - 1)


def banded_cholesky(band: np.ndarray) -> list[list[float]]:
    """Cholesky factor of an SPD band matrix given as band[j, r] = A[j, j - r], r = 0..b."""
    m, b1 = band.shape
    b = b1 - 1
    a = band.tolist()
    low: list[list[float]] = [[0.0] * b1 for _ in range(m)]
    for j in range(m):
        row = low[j]
        for r in range(min(b, j), 0, -1):
            k = j - r
            rk = low[k]
            acc = a[j][r]
            for q in range(max(0, j - b), k):
                acc -= row[j - q] * rk[k - q]
            row[r] = acc / rk[0]
        diag = a[j][0] - sum(row[r] * row[r] for r in range(1, b1))
        if diag <= 0.0:
            raise np.linalg.LinAlgError("racing-line QP: matrix not positive definite")
        row[0] = diag**0.5
    return low


def banded_solve(low: list[list[float]], rhs: np.ndarray) -> np.ndarray:
    """Solve L L' x = rhs with the factor from banded_cholesky."""
    m = len(low)
    b = len(low[0]) - 1
    y = rhs.tolist()
    for j in range(m):
        row = low[j]
        acc = y[j]
        for r in range(1, min(b, j) + 1):
            acc -= row[r] * y[j - r]
        y[j] = acc / row[0]
    for j in range(m - 1, -1, -1):
        acc = y[j]
        for r in range(1, min(b, m - 1 - j) + 1):
            acc -= low[j + r][r] * y[j + r]
        y[j] = acc / low[j][0]
    return np.asarray(y)


def solve_box_qp(
    hess: np.ndarray,
    grad: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_iter: int,
    guess: np.ndarray | None = None,
) -> np.ndarray:
    """argmin 1/2 a'Ha + g'a subject to lower <= a <= upper, H cyclic pentadiagonal (M, M).

    Primal-dual active set: bounds predicted active are imposed by a stiff penalty, so every
    iteration is one banded Cholesky solve in the folded order (O(M)). Stops when the active
    set repeats (also a 2-cycle, which PDAS can enter when H is not an M-matrix).
    """
    m = grad.shape[0]
    pos = fold_order(m)
    inv = np.argsort(pos)  # folded position -> loop index
    hf = hess[np.ix_(inv, inv)]
    band = np.stack([np.r_[np.zeros(r), np.diagonal(hf, -r)] for r in range(5)], axis=1)
    scale = float(np.mean(np.diag(hess)))
    band[:, 0] += 1e-9 * scale
    stiff = 1e8 * scale
    a = np.zeros(m)
    # A guess (the coarse solution) seeds the active sets: bounds it touches start active.
    active_up = np.zeros(m, dtype=bool) if guess is None else guess >= upper - 1e-3
    active_lo = np.zeros(m, dtype=bool) if guess is None else guess <= lower + 1e-3
    history: list[bytes] = []
    for _ in range(max_iter):
        pen = np.where(active_up | active_lo, stiff, 0.0)
        target = np.where(active_up, upper, np.where(active_lo, lower, 0.0))
        band_it = band.copy()
        band_it[:, 0] += pen[inv]
        low = banded_cholesky(band_it)
        a = banded_solve(low, (-grad + pen * target)[inv])[pos]
        mult = -(hess @ a + grad)
        new_up = (active_up & (mult > 0)) | (~active_up & ~active_lo & (a > upper))
        new_lo = (active_lo & (mult < 0)) | (~active_up & ~active_lo & (a < lower))
        key = new_up.tobytes() + new_lo.tobytes()
        if key in history[-2:]:
            break
        history.append(key)
        active_up, active_lo = new_up, new_lo
    return np.clip(a, lower, upper)


def min_curvature_line(
    centerline: ClosedCurve,
    width_left_m: np.ndarray,
    width_right_m: np.ndarray,
    config: RacelineConfig = RacelineConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Racing-line points (P, 2) and their centerline arclengths (P,).

    width_*_m (M,) are given on the centerline grid; the line stays within
    [-width_right + margin, width_left - margin] of the centerline everywhere it is sampled.
    """
    p = max(int(round(centerline.length_m / config.spacing_m)), 16)
    s = np.arange(p) * (centerline.length_m / p)
    c = centerline.point_at(s)  # (P, 2)
    h = centerline.heading_at(s)
    n = np.stack([-np.sin(h), np.cos(h)], axis=1)  # (P, 2) left normals
    wl = np.interp(s, centerline.s_m, width_left_m, period=centerline.length_m)
    wr = np.interp(s, centerline.s_m, width_right_m, period=centerline.length_m)
    upper = wl - config.margin_m
    lower = -wr + config.margin_m
    if np.any(upper < lower):
        raise ValueError(
            f"track narrower than the car margin 2 x {config.margin_m:.2f} m at "
            f"s = {s[np.argmax(upper < lower)]:.0f} m"
        )
    guess = None
    if p > 160:
        # Coarse-to-fine: the active sets of a 3x coarser solution are a good first guess,
        # which cuts the fine active-set iterations from dozens to a few.
        coarse_cfg = dataclasses.replace(config, spacing_m=3.0 * config.spacing_m)
        coarse_xy, coarse_s = min_curvature_line(
            centerline, width_left_m, width_right_m, coarse_cfg
        )
        c_c = centerline.point_at(coarse_s)
        h_c = centerline.heading_at(coarse_s)
        a_c = np.sum((coarse_xy - c_c) * np.stack([-np.sin(h_c), np.cos(h_c)], 1), axis=1)
        guess = np.interp(s, coarse_s, a_c, period=centerline.length_m)
    hess, grad = curvature_qp(c, n)
    a = solve_box_qp(hess, grad, lower, upper, config.max_iterations, guess)
    return c + a[:, None] * n, s
