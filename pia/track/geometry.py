"""The `Track`: an immutable closed circuit (centerline, widths, borders, racing line) and
its batched geometry queries (projection, rays, look-ahead curvature, inside test, lap line).

Conventions: arclength s runs along the direction of travel from the start/finish line
(s = 0); lateral offsets and widths are positive to the LEFT of travel; curvature is
positive for a left turn. All queries take a leading batch axis N (cars).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from pia.track import kernels, validate
from pia.track.corridor import Corridor
from pia.track.curves import ClosedCurve, PeriodicInterp
from pia.track.raceline import RacelineConfig, min_curvature_line
from pia.track.raster import ClearanceGrid

CENTER_SPACING_M = 1.0  # centerline grid; racing line is resampled to the same 1 m grid


class Projection(NamedTuple):
    """Frenet coordinates of N points: on the centerline and on the racing line."""

    s_m: np.ndarray
    """(N,) centerline arclength in [0, length_m)."""
    center_offset_m: np.ndarray
    """(N,) signed distance from the centerline, positive = left of travel."""
    raceline_s_m: np.ndarray
    """(N,) racing-line arclength in [0, raceline.length_m)."""
    raceline_offset_m: np.ndarray
    """(N,) signed distance from the racing line, positive = left of travel."""


@dataclass(frozen=True, eq=False)
class Raceline:
    """The racing line on a uniform 1 m grid."""

    curve: ClosedCurve
    """The line as a closed curve (xy, heading, curvature)."""
    center_s_m: np.ndarray
    """(P,) centerline arclength of each optimisation point (increasing)."""
    own_s_m: np.ndarray
    """(P,) racing-line arclength of the same points: the map used to carry the hint over."""
    center_period_m: float
    """Length of the centerline that center_s_m refers to."""

    @property
    def xy(self) -> np.ndarray:
        return self.curve.xy

    @property
    def s_m(self) -> np.ndarray:
        return self.curve.s_m

    @property
    def curvature_1pm(self) -> np.ndarray:
        return self.curve.curvature_1pm

    @property
    def length_m(self) -> float:
        return self.curve.length_m

    def s_from_center(self, center_s_m: np.ndarray) -> np.ndarray:
        """Racing-line arclength beside centerline arclength (linear, wrapping)."""
        period = self.center_period_m
        q = np.mod(np.asarray(center_s_m, dtype=np.float64) - self.center_s_m[0], period)
        xp = np.r_[self.center_s_m - self.center_s_m[0], period]
        fp = np.r_[self.own_s_m, self.own_s_m[0] + self.length_m]
        return np.mod(np.interp(q, xp, fp), self.length_m)


@dataclass(frozen=True, eq=False)
class Track:
    """A closed circuit. Immutable: arrays are read-only, so one instance serves many envs."""

    name: str
    """Built-in name, TUMFTM stem or file stem."""
    centerline: ClosedCurve
    """The centerline on a ~1 m grid, in driving order, s = 0 at the start/finish line."""
    width_left_m: np.ndarray
    """(M,) distance from the centerline to the left border (left of travel), metres."""
    width_right_m: np.ndarray
    """(M,) distance from the centerline to the right border, metres."""
    raceline: Raceline
    """The minimum-curvature racing line (or a given one)."""
    source: str = "builtin"
    """Where the geometry came from (builtin, a file path, analytic)."""
    grid_cell_m: float = field(default=1.0, repr=False)
    """Cell size of the clearance grid behind rays, inside tests and the global projection."""

    def __post_init__(self) -> None:
        self.width_left_m.setflags(write=False)
        self.width_right_m.setflags(write=False)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_centerline(
        cls,
        name: str,
        points_xy: np.ndarray,
        width_right_m: np.ndarray,
        width_left_m: np.ndarray,
        raceline_xy: np.ndarray | None = None,
        raceline_config: RacelineConfig | None = None,
        source: str = "builtin",
        where: str = "array input",
    ) -> Track:
        """Build a track from centerline points (M, 2) in driving order (not closed) and the
        border distances per point; the racing line is optimised unless one is given.

        The input and the resulting geometry are checked first (pia.track.validate): a
        TrackGeometryError names `where` (a file path, or 'array input') and the index."""
        pts, wr_in, wl_in = validate.centerline_input(points_xy, width_right_m, width_left_m, where)
        center, w = ClosedCurve.through_points(pts, CENTER_SPACING_M, np.stack([wr_in, wl_in], 1))
        wr, wl = w[:, 0].copy(), w[:, 1].copy()
        cfg = raceline_config or RacelineConfig()
        validate.track_geometry(
            center.xy,
            center.curvature_1pm,
            center.length_m,
            wl,
            wr,
            _offset(center.xy, center.heading_rad, wl),
            _offset(center.xy, center.heading_rad, -wr),
            pts,
            where,
            margin_m=cfg.margin_m if raceline_xy is None else None,
        )
        if raceline_xy is None:
            line_xy, line_center_s = min_curvature_line(center, wl, wr, cfg)
        else:
            line_xy = validate.raceline_input(raceline_xy, where)
            line_center_s, offset = center.locate(line_xy, center.nearest_s(line_xy))
            validate.raceline_inside(
                line_xy, offset, *_widths(center, wl, wr, line_center_s), where
            )
        line, _ = ClosedCurve.through_points(line_xy, CENTER_SPACING_M)
        raceline = _raceline_map(line, line_xy, np.asarray(line_center_s), center.length_m)
        return cls(name, center, wl, wr, raceline, source)

    # -- read-only views ---------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return self.centerline.length_m

    @property
    def xy(self) -> np.ndarray:
        return self.centerline.xy

    @property
    def s_m(self) -> np.ndarray:
        return self.centerline.s_m

    @property
    def heading_rad(self) -> np.ndarray:
        return self.centerline.heading_rad

    @property
    def curvature_1pm(self) -> np.ndarray:
        return self.centerline.curvature_1pm

    @cached_property
    def left_border_xy(self) -> np.ndarray:
        """(M, 2) left border: centerline + width_left * left normal."""
        return self._border(self.width_left_m)

    @cached_property
    def right_border_xy(self) -> np.ndarray:
        """(M, 2) right border: centerline - width_right * left normal."""
        return self._border(-self.width_right_m)

    def _border(self, offset_m: np.ndarray) -> np.ndarray:
        out = _offset(self.xy, self.heading_rad, offset_m)
        out.setflags(write=False)
        return out

    @property
    def start_xy(self) -> np.ndarray:
        """(2,) centre of the start/finish line (s = 0)."""
        return self.xy[0].copy()

    @property
    def start_heading_rad(self) -> float:
        return float(self.heading_rad[0])

    @cached_property
    def corridor(self) -> Corridor:
        """Gates cutting the track into quads, for the border rays."""
        return Corridor.build(
            self.s_m,
            self.left_border_xy,
            self.right_border_xy,
            self.curvature_1pm,
            self.width_left_m,
            self.width_right_m,
            self.length_m,
        )

    @cached_property
    def grid(self) -> ClearanceGrid:
        return ClearanceGrid.build(
            self.centerline, self.width_left_m, self.width_right_m, self.grid_cell_m
        )

    # -- queries -------------------------------------------------------------------------
    @cached_property
    def _widths_interp(self) -> PeriodicInterp:
        return PeriodicInterp(self.s_m, (self.width_left_m, self.width_right_m), self.length_m)

    def widths_at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) border distances at centerline arclength s (...,): np.interp with
        period = the lap length (the table built once, curves.PeriodicInterp)."""
        wl, wr = self._widths_interp(s_m)
        return wl, wr

    def heading_at(self, s_m: np.ndarray) -> np.ndarray:
        """(N,) direction of travel of the centerline at arclength s, radians."""
        return self.centerline.heading_at(np.asarray(s_m, dtype=np.float64))

    def project(self, xy: np.ndarray, s_hint_m: np.ndarray | None = None) -> Projection:
        """Frenet coordinates of xy (N, 2) on the centerline and on the racing line.

        With s_hint_m (N,) (the previous step's s), the search starts there and moves at
        most ~30 m per Newton step, so it stays on the right branch at the start/finish wrap
        and at a self-crossing (Suzuka). Without it, the global nearest point is used (the
        clearance grid near the track, a brute-force search elsewhere).
        """
        xy = _as_points(xy)
        if s_hint_m is None:
            s0 = self._global_s(xy)
        else:
            s0 = np.broadcast_to(np.asarray(s_hint_m, dtype=np.float64), xy.shape[:1])
            _check_finite(s0, "s_hint_m")
        s, d = kernels.locate(self.centerline, xy, s0, iterations=3)
        rs, rd = kernels.locate(self.raceline.curve, xy, self.raceline.s_from_center(s), 3)
        return Projection(s, d, rs, rd)

    def _global_s(self, xy: np.ndarray) -> np.ndarray:
        s0 = self.grid.s_hint(xy)
        far = np.isnan(s0)
        if np.any(far):
            s0[far] = self.centerline.nearest_s(xy[far])
        return s0

    def raceline_curvature_ahead(
        self, raceline_s_m: np.ndarray, distances_m: np.ndarray
    ) -> np.ndarray:
        """(N, K) signed racing-line curvature (1/m, + = left) at raceline_s + distances (K,),
        wrapping past the start/finish line."""
        s = np.asarray(raceline_s_m, dtype=np.float64).reshape(-1)
        _check_finite(s, "raceline_s_m")
        distances = np.asarray(distances_m, dtype=np.float64).reshape(-1)
        return kernels.curvature_ahead(self.raceline.curve, s, distances)

    def ray_distances(
        self,
        xy: np.ndarray,
        yaw_rad: np.ndarray,
        angles_rad: np.ndarray,
        max_range_m: float = 200.0,
        s_hint_m: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N, K) distance from xy (N, 2) to the first border along yaw + angles (K,)
        (relative to the car's yaw), capped at max_range_m; 0 for points off the track.

        s_hint_m (N,): the cars' centerline s if known (saves a projection)."""
        xy = _as_points(xy)
        yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), xy.shape[:1])
        _check_finite(yaw, "yaw_rad")
        angles = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
        s0 = self._global_s(xy) if s_hint_m is None else np.asarray(s_hint_m, dtype=np.float64)
        s, d = kernels.locate(self.centerline, xy, np.broadcast_to(s0, xy.shape[:1]), 3)
        wl, wr = self.widths_at(s)
        out = self.corridor.ray_distances(xy, s, yaw, angles, max_range_m)
        inside = (d <= wl) & (d >= -wr)
        return np.where(inside[:, None], out, 0.0)

    def contains(self, points: np.ndarray, s_hint_m: np.ndarray | None = None) -> np.ndarray:
        """(N, P) True where points (N, P, 2) (e.g. the four wheels) lie on the track.

        Each point is projected starting from its car's hint (N,), so a wheel is judged
        against the piece of track its car is on (right at a self-crossing)."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 3 or pts.shape[-1] != 2:
            raise ValueError(f"points must have shape (N, P, 2), got {pts.shape}")
        _check_finite(pts, "points")
        n, p, _ = pts.shape
        flat = pts.reshape(n * p, 2)
        if s_hint_m is None:
            s0 = self._global_s(flat)
        else:
            s0 = np.repeat(np.broadcast_to(np.asarray(s_hint_m, float), (n,)), p)
        s, d = kernels.locate(self.centerline, flat, s0, iterations=3)
        wl, wr = self.widths_at(s)
        return ((d <= wl) & (d >= -wr)).reshape(n, p)

    def lap_crossing(self, s_prev_m: np.ndarray, s_new_m: np.ndarray) -> np.ndarray:
        """(N,) fraction in [0, 1) of the step at which s = 0 was crossed forwards, else NaN.

        A forward crossing is a wrap from near length_m to near 0 (a jump of more than half a
        lap backwards in s); the fraction interpolates s linearly over the step."""
        s0 = np.asarray(s_prev_m, dtype=np.float64)
        s1 = np.asarray(s_new_m, dtype=np.float64)
        length = self.length_m
        wrapped = (s1 - s0) < -0.5 * length
        travelled = s1 + length - s0
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = (length - s0) / travelled
        frac = np.clip(frac, 0.0, np.nextafter(1.0, 0.0))
        return np.where(wrapped, frac, np.nan)

    # -- analytic tracks -----------------------------------------------------------------
    @classmethod
    def circle(cls, radius_m: float, width_m: float, spacing_m: float = 2.0) -> Track:
        """Anticlockwise circle of centerline radius R, centred at the origin, starting at
        (R, 0) heading +y; the left border (inside) is at R - W/2."""
        from pia.track.procedural import circle_points

        where = f"Track.circle(radius_m={radius_m!r}, width_m={width_m!r})"
        _check_sizes(where, radius_m=radius_m, width_m=width_m, spacing_m=spacing_m)
        pts = circle_points(radius_m, spacing_m)
        half = np.full(pts.shape[0], 0.5 * width_m)
        return cls.from_centerline(
            f"circle-{radius_m:g}", pts, half, half, source="analytic", where=where
        )

    @classmethod
    def stadium(
        cls, straight_m: float, radius_m: float, width_m: float, spacing_m: float = 2.0
    ) -> Track:
        """Anticlockwise stadium: two straights of straight_m joined by half circles of
        radius_m, starting at the middle of the lower straight heading +x."""
        from pia.track.procedural import stadium_points

        where = (
            f"Track.stadium(straight_m={straight_m!r}, radius_m={radius_m!r}, width_m={width_m!r})"
        )
        _check_sizes(
            where, straight_m=straight_m, radius_m=radius_m, width_m=width_m, spacing_m=spacing_m
        )
        pts = stadium_points(straight_m, radius_m, spacing_m)
        half = np.full(pts.shape[0], 0.5 * width_m)
        return cls.from_centerline(
            f"stadium-{straight_m:g}-{radius_m:g}", pts, half, half, source="analytic", where=where
        )


def _raceline_map(
    line: ClosedCurve, knots_xy: np.ndarray, center_s_m: np.ndarray, center_length_m: float
) -> Raceline:
    """Pair each racing-line knot's own arclength with its centerline arclength.

    The centerline arclengths are made monotone (unwrapped, then rolled to start at the
    smallest) so that the map can be interpolated; own arclengths are chord sums scaled to
    the spline length (they only seed the Newton search)."""
    chord = np.linalg.norm(np.roll(knots_xy, -1, axis=0) - knots_xy, axis=1)
    own = np.r_[0.0, np.cumsum(chord)[:-1]] * (line.length_m / chord.sum())
    cs = np.unwrap(np.mod(center_s_m, center_length_m), period=center_length_m)
    cs = np.maximum.accumulate(cs)
    cs = np.mod(cs, center_length_m)
    k = int(np.argmin(cs))
    cs = np.roll(cs, -k)
    own = np.unwrap(np.roll(own, -k), period=line.length_m)
    cs = np.maximum.accumulate(cs)
    return Raceline(line, cs, own, center_length_m)


def _check_sizes(where: str, **sizes_m: float) -> None:
    """TrackGeometryError unless every size (m) of an analytic track is finite and > 0."""
    for name, value in sizes_m.items():
        try:
            ok = bool(np.isfinite(value) and value > 0.0)
        except TypeError:
            ok = False
        if not ok:
            raise validate.TrackGeometryError(
                f"{where}: {name} must be finite and > 0, got {value!r}"
            )


def _offset(xy: np.ndarray, heading_rad: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """(M, 2) points offset_m (M,) along the left normal of a curve xy (M, 2)."""
    return xy + offset_m[:, None] * np.stack([-np.sin(heading_rad), np.cos(heading_rad)], axis=1)


def _widths(
    center: ClosedCurve, wl: np.ndarray, wr: np.ndarray, s_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) widths (N,) at centerline arclengths s_m (N,)."""
    per = center.length_m
    return np.interp(s_m, center.s_m, wl, period=per), np.interp(s_m, center.s_m, wr, period=per)


def _as_points(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (N, 2), got {xy.shape}")
    _check_finite(xy, "xy")
    return xy


def _check_finite(arr: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{what} contains NaN or inf (first at index {tuple(bad)})")
