"""Closed planar curves: a periodic cubic spline through points and a uniform-arclength
polyline with heading, signed curvature and a Newton projection onto it.

Every curve in `pia.track` (centerline, racing line) is a `ClosedCurve`: a closed loop sampled
on a uniform arclength grid (about 1 m), so a point at arclength s is found by indexing,
never by searching.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DENSE_PER_INTERVAL = 16  # spline samples per input interval when measuring arclength


def wrap_angle(angle_rad: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


class PeriodicInterp:
    """`np.interp(x, xp, fp, period=period)` for several fp over one xp, the table built
    once: with `period`, numpy sorts xp mod period and wraps one node onto each end on
    every call (~0.1 ms for a 4000-node lap); this does that here, once, and each call is
    numpy's own step (x mod period, then the plain interp), so the values are the same,
    bit for bit."""

    def __init__(self, xp: np.ndarray, fps: tuple[np.ndarray, ...], period: float):
        self.period = abs(float(period))
        xp = np.asarray(xp, dtype=np.float64) % self.period
        order = np.argsort(xp)
        xp = xp[order]
        self.xp = np.concatenate((xp[-1:] - self.period, xp, xp[0:1] + self.period))
        self.fps = tuple(
            np.concatenate((f[order][-1:], f[order], f[order][0:1]))
            for f in (np.asarray(f) for f in fps)
        )

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """The interpolated values of every fp at x (...,), in the order given."""
        x = np.asarray(x, dtype=np.float64) % self.period
        return tuple(np.interp(x, self.xp, fp) for fp in self.fps)


def periodic_spline_second_derivatives(y: np.ndarray) -> np.ndarray:
    """Second derivatives of the periodic cubic spline through y (M, D) at unit knot spacing.

    The spline conditions m[i-1] + 4 m[i] + m[i+1] = 6 (y[i+1] - 2 y[i] + y[i-1]) form a
    circulant system, solved exactly in Fourier space (eigenvalues 4 + 2 cos w > 0).
    """
    m = y.shape[0]
    rhs = 6.0 * (np.roll(y, -1, axis=0) - 2.0 * y + np.roll(y, 1, axis=0))  # (M, D)
    eig = 4.0 + 2.0 * np.cos(2.0 * np.pi * np.arange(m) / m)  # (M,)
    return np.real(np.fft.ifft(np.fft.fft(rhs, axis=0) / eig[:, None], axis=0))


def periodic_spline_eval(
    y: np.ndarray, m2: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, first and second derivative (per unit u) of the periodic spline at u (K,)."""
    n = y.shape[0]
    i = np.floor(u).astype(np.int64) % n
    j = (i + 1) % n
    t = (u - np.floor(u))[:, None]  # (K, 1)
    s = 1.0 - t
    value = s * y[i] + t * y[j] + ((s**3 - s) * m2[i] + (t**3 - t) * m2[j]) / 6.0
    d1 = y[j] - y[i] + (-(3.0 * s**2 - 1.0) * m2[i] + (3.0 * t**2 - 1.0) * m2[j]) / 6.0
    d2 = s * m2[i] + t * m2[j]
    return value, d1, d2


@dataclass(frozen=True, eq=False)
class ClosedCurve:
    """A closed loop on a uniform arclength grid; index k sits at s = k * ds_m."""

    xy: np.ndarray
    """(M, 2) points in metres, in driving order, the first point not repeated."""
    heading_rad: np.ndarray
    """(M,) direction of travel, atan2(dy, dx)."""
    curvature_1pm: np.ndarray
    """(M,) signed curvature in 1/m, positive = turning left."""
    length_m: float
    """Length of the closed loop."""

    def __post_init__(self) -> None:
        for value in (self.xy, self.heading_rad, self.curvature_1pm):
            value.setflags(write=False)

    @property
    def ds_m(self) -> float:
        return self.length_m / self.xy.shape[0]

    @property
    def s_m(self) -> np.ndarray:
        s = np.arange(self.xy.shape[0]) * self.ds_m
        s.setflags(write=False)
        return s

    @classmethod
    def through_points(
        cls, points: np.ndarray, spacing_m: float = 1.0, extras: np.ndarray | None = None
    ) -> tuple[ClosedCurve, np.ndarray | None]:
        """Periodic cubic spline through points (M, 2), resampled every ~spacing_m of arclength.

        extras (M, E): per-point values (e.g. widths), linearly interpolated to the new grid.
        Returns the curve and the resampled extras (N, E) (None if none were given).
        """
        pts = np.asarray(points, dtype=np.float64)
        n_in = pts.shape[0]
        m2 = periodic_spline_second_derivatives(pts)
        u_dense = np.arange(n_in * DENSE_PER_INTERVAL + 1) / DENSE_PER_INTERVAL
        p_dense, _, _ = periodic_spline_eval(pts, m2, u_dense)
        chord = np.linalg.norm(np.diff(p_dense, axis=0), axis=1)
        s_dense = np.concatenate([[0.0], np.cumsum(chord)])
        length_m = float(s_dense[-1])
        n_out = max(int(round(length_m / spacing_m)), 8)
        s_out = np.arange(n_out) * (length_m / n_out)
        u_out = np.interp(s_out, s_dense, u_dense)
        xy, d1, d2 = periodic_spline_eval(pts, m2, u_out)
        heading = np.arctan2(d1[:, 1], d1[:, 0])
        speed = np.linalg.norm(d1, axis=1)
        curvature = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
        extras_out = None
        if extras is not None:
            ex = np.asarray(extras, dtype=np.float64).reshape(n_in, -1)
            ex_closed = np.concatenate([ex, ex[:1]], axis=0)  # (M+1, E)
            knots = np.arange(n_in + 1)
            extras_out = np.stack(
                [np.interp(u_out, knots, ex_closed[:, e]) for e in range(ex.shape[1])], axis=1
            )
        return cls(xy, heading, curvature, length_m), extras_out

    def _index(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid index below s, the next index (wrapping) and the fraction between them."""
        u = np.mod(s_m, self.length_m) / self.ds_m
        i = np.floor(u).astype(np.int64)
        frac = u - i
        i %= self.xy.shape[0]
        return i, (i + 1) % self.xy.shape[0], frac

    def point_at(self, s_m: np.ndarray) -> np.ndarray:
        """(..., 2) position at arclength s (linear between grid points)."""
        i, j, f = self._index(np.asarray(s_m, dtype=np.float64))
        return self.xy[i] + f[..., None] * (self.xy[j] - self.xy[i])

    def heading_at(self, s_m: np.ndarray) -> np.ndarray:
        """(...,) heading at arclength s, interpolated along the shorter way round."""
        i, j, f = self._index(np.asarray(s_m, dtype=np.float64))
        h = self.heading_rad
        return wrap_angle(h[i] + f * wrap_angle(h[j] - h[i]))

    def curvature_at(self, s_m: np.ndarray) -> np.ndarray:
        """(...,) signed curvature at arclength s, 1/m."""
        i, j, f = self._index(np.asarray(s_m, dtype=np.float64))
        k = self.curvature_1pm
        return k[i] + f * (k[j] - k[i])

    def locate(
        self, xy: np.ndarray, s0_m: np.ndarray, iterations: int = 3, max_step_m: float = 30.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Frenet coordinates (s, offset) of points xy (..., 2), starting the search at s0.

        Newton steps on the foot of the normal: ds = along / (1 - curvature * offset)
        (the Frenet metric), each capped at max_step_m so that a start on the right branch
        (the hint) keeps the answer there. Offset is positive to the left of travel.
        """
        s = np.asarray(s0_m, dtype=np.float64)
        x = xy[..., 0]
        y = xy[..., 1]
        for it in range(iterations + 1):
            c = self.point_at(s)
            h = self.heading_at(s)
            tx, ty = np.cos(h), np.sin(h)
            ex = x - c[..., 0]
            ey = y - c[..., 1]
            offset = tx * ey - ty * ex
            if it == iterations:
                break
            along = tx * ex + ty * ey
            metric = np.maximum(1.0 - self.curvature_at(s) * offset, 0.2)
            s = s + np.clip(along / metric, -max_step_m, max_step_m)
        s = np.mod(s, self.length_m)
        return np.where(s >= self.length_m, 0.0, s), offset

    def nearest_s(self, xy: np.ndarray, chunk: int = 256) -> np.ndarray:
        """(N,) arclength of the nearest grid point to each of xy (N, 2): global brute force."""
        out = np.empty(xy.shape[0])
        for a in range(0, xy.shape[0], chunk):
            d2 = np.sum((xy[a : a + chunk, None, :] - self.xy[None, :, :]) ** 2, axis=-1)
            out[a : a + chunk] = np.argmin(d2, axis=1) * self.ds_m
        return out
