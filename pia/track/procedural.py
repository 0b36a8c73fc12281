"""Seeded procedural circuits: a star-shaped polygon whose corners are rounded by circular
arcs (hairpins of ~15 m radius to sweepers of several hundred metres) joined by straights.

Why this shape: a polygon whose vertices are sorted by angle around a centre never crosses
itself, and rounding a corner inside its two edges keeps it that way; the corner radius is
drawn from the corner's turning angle as on real circuits (sharp turns are slow hairpins,
gentle ones are fast sweepers). Every candidate is still checked (`layout_problems`):
length 2-6 km, no self-intersection, borders that neither fold (radius > half-width) nor
touch another part of the track; a failed candidate is redrawn from the same seed stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_STRAIGHT_M = 30.0  # shortest straight between two rounded corners


@dataclass(frozen=True)
class LayoutConfig:
    """Parameters of one procedural circuit."""

    seed: int
    """Seed of the numpy Generator that draws everything."""
    length_m: float = 4000.0
    """Target lap length (the result is within ~10 %)."""
    corners: int = 10
    """Number of polygon vertices (corners) before rounding."""
    width_m: float = 12.0
    """Mean total width; varies slowly by up to +-1.5 m, clipped to 10-16 m."""
    hairpins: int = 2
    """How many vertices are pushed outwards to make sharp (hairpin) corners."""
    dents: int = 2
    """How many vertices are pulled inwards to make right-handers (for anticlockwise)."""
    clockwise: bool = False
    """Direction of travel."""
    gap_m: float = 8.0
    """Minimum grass between borders of different parts of the track."""


def circle_points(radius_m: float, spacing_m: float) -> np.ndarray:
    """(M, 2) anticlockwise circle from (R, 0)."""
    n = max(int(round(2 * np.pi * radius_m / spacing_m)), 16)
    a = 2 * np.pi * np.arange(n) / n
    return np.stack([radius_m * np.cos(a), radius_m * np.sin(a)], axis=1)


def stadium_points(straight_m: float, radius_m: float, spacing_m: float) -> np.ndarray:
    """(M, 2) anticlockwise stadium starting mid lower straight, heading +x."""
    return _arc_path(
        [
            (straight_m / 2, 0.0),
            (radius_m, np.pi),
            (straight_m, 0.0),
            (radius_m, np.pi),
            (straight_m / 2, 0.0),
        ],
        spacing_m,
    )


def rounded_rectangle_points(
    long_m: float, short_m: float, radius_m: float, spacing_m: float
) -> np.ndarray:
    """(M, 2) anticlockwise oval with four quarter turns (Indianapolis-like)."""
    q = np.pi / 2
    parts = [(long_m / 2, 0.0)]
    for straight in (short_m, long_m, short_m):
        parts += [(radius_m, q), (straight, 0.0)]
    parts += [(radius_m, q), (long_m / 2, 0.0)]
    return _arc_path(parts, spacing_m)


def _arc_path(parts: list[tuple[float, float]], spacing_m: float) -> np.ndarray:
    """Chain of (length or radius, turn angle) pieces: angle 0 = straight of that length,
    angle a != 0 = arc of that radius turning by a (left if positive). Drops the last point
    (the loop is closed by the caller's convention)."""
    pts = [np.zeros(2)]
    heading = 0.0
    for size, turn in parts:
        if turn == 0.0:
            n = max(int(np.ceil(size / spacing_m)), 1)
            step = np.array([np.cos(heading), np.sin(heading)]) * (size / n)
            base = pts[-1]
            pts.extend([base + step * (k + 1) for k in range(n)])
        else:
            n = max(int(np.ceil(abs(turn) * size / spacing_m)), 2)
            side = np.sign(turn)
            centre = pts[-1] + side * size * np.array([-np.sin(heading), np.cos(heading)])
            a0 = heading - side * np.pi / 2
            for k in range(1, n + 1):
                a = a0 + turn * k / n
                pts.append(centre + size * np.array([np.cos(a), np.sin(a)]))
            heading += turn
    return np.array(pts[:-1])


def corner_radius_m(turn_rad: float, rng: np.random.Generator) -> float:
    """Radius for a corner turning by |turn|: hairpins ~15 m, sweepers up to ~400 m."""
    a = abs(turn_rad)
    if a > 2.2:
        return rng.uniform(14.0, 22.0)
    if a > 1.4:
        return rng.uniform(20.0, 60.0)
    if a > 0.7:
        return rng.uniform(40.0, 150.0)
    return rng.uniform(120.0, 400.0)


def _polygon(cfg: LayoutConfig, rng: np.random.Generator) -> np.ndarray:
    """(K, 2) star-shaped polygon (anticlockwise) with the requested features."""
    k = cfg.corners
    angle = 2 * np.pi * (np.arange(k) + rng.uniform(-0.3, 0.3, k)) / k
    radius = rng.uniform(0.7, 1.0, k)
    picks = rng.permutation(k)
    radius[picks[: cfg.hairpins]] *= rng.uniform(1.5, 1.9, cfg.hairpins)
    radius[picks[cfg.hairpins : cfg.hairpins + cfg.dents]] *= rng.uniform(0.45, 0.6, cfg.dents)
    aspect = rng.uniform(1.0, 1.8)
    poly = np.stack([aspect * radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    perimeter = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1).sum()
    return poly * (cfg.length_m / perimeter)


def _round_corners(poly: np.ndarray, rng: np.random.Generator, spacing_m: float):
    """Centerline (M, 2) through the polygon with each corner replaced by a tangent arc."""
    k = poly.shape[0]
    edge = np.roll(poly, -1, axis=0) - poly  # edge i: vertex i -> i+1
    edge_len = np.linalg.norm(edge, axis=1)
    edge_dir = edge / edge_len[:, None]
    heading = np.arctan2(edge_dir[:, 1], edge_dir[:, 0])
    turn = (heading - np.roll(heading, 1) + np.pi) % (2 * np.pi) - np.pi  # at vertex i
    radius = np.array([corner_radius_m(t, rng) for t in turn])
    tangent = radius * np.tan(np.abs(turn) / 2)
    # Shrink corners that do not fit between their neighbours (keep >= 14 m radius).
    for _ in range(3):
        room = edge_len - MIN_STRAIGHT_M  # edge i carries tangent[i] + tangent[i+1]
        need = tangent + np.roll(tangent, -1)
        factor = np.minimum(1.0, np.maximum(room, 1e-6) / need)
        shrink = np.minimum(factor, np.roll(factor, 1))
        radius = np.maximum(radius * shrink, 14.0)
        tangent = radius * np.tan(np.abs(turn) / 2)
    if np.any(tangent + np.roll(tangent, -1) > edge_len - MIN_STRAIGHT_M + 1e-6):
        return None, radius
    parts = []
    for i in range(k):
        j = (i + 1) % k
        parts.append((radius[i], turn[i]))
        parts.append((edge_len[i] - tangent[i] - tangent[j], 0.0))
    # Start in the middle of the longest straight, like a start/finish straight.
    longest = int(np.argmax(edge_len - tangent - np.roll(tangent, -1)))
    order = [2 * longest + 1] + list(range(2 * longest + 2, 2 * k)) + list(range(2 * longest + 1))
    first = parts[order[0]]
    seq = [(first[0] / 2, 0.0)] + [parts[o] for o in order[1:]] + [(first[0] / 2, 0.0)]
    pts = _arc_path(seq, spacing_m)
    nxt = (longest + 1) % k
    start = poly[nxt] - edge_dir[longest] * (tangent[nxt] + first[0] / 2)
    rot = heading[longest]
    c, s = np.cos(rot), np.sin(rot)
    return pts @ np.array([[c, s], [-s, c]]) + start, radius


def _widths(n: int, cfg: LayoutConfig, rng: np.random.Generator) -> np.ndarray:
    """(M,) total width: the mean plus a slow random wave, within 10-16 m."""
    phase = rng.uniform(0, 2 * np.pi, 3)
    u = 2 * np.pi * np.arange(n) / n
    wave = sum(np.sin((f + 1) * 2 * u + phase[f]) / (f + 1) for f in range(3))
    return np.clip(cfg.width_m + 0.8 * wave, 10.0, 16.0)


def layout_problems(xy: np.ndarray, width_m: np.ndarray, gap_m: float) -> list[str]:
    """What makes centerline xy (M, 2) with total width (M,) an invalid circuit ([] if none).

    Checks length (2-6 km), that the half-width stays below the corner radius (borders do
    not fold) and that points far apart along the track are farther apart in the plane
    than their half-widths plus gap_m (no crossing, no touching borders)."""
    problems = []
    seg = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
    length = seg.sum()
    if not 2000.0 <= length <= 6000.0:
        return [f"length {length:.0f} m outside 2-6 km"]
    step = max(1, int(round(5.0 / np.mean(seg))))
    p = xy[::step]
    w = width_m[::step]
    s = np.cumsum(seg)[::step]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    ds = np.abs(s[:, None] - s[None])
    ds = np.minimum(ds, length - ds)
    need = 0.5 * (w[:, None] + w[None]) + gap_m
    conflict = (d < need) & (ds > 0.5 * np.pi * d + 2 * need)
    if np.any(conflict):
        i, j = np.argwhere(conflict)[0]
        problems.append(f"parts at s={s[i]:.0f} m and s={s[j]:.0f} m are {d[i, j]:.1f} m apart")
    return problems


def generate_layout(cfg: LayoutConfig, spacing_m: float = 2.0, max_attempts: int = 200):
    """Centerline (M, 2) and total width (M,) of a valid circuit drawn from cfg.seed."""
    rng = np.random.default_rng(cfg.seed)
    for _ in range(max_attempts):
        poly = _polygon(cfg, rng)
        xy, radius = _round_corners(poly, rng, spacing_m)
        if xy is None:
            continue
        width = _widths(xy.shape[0], cfg, rng)
        if 0.5 * width.max() + 2.0 > radius.min():
            continue
        if layout_problems(xy, width, cfg.gap_m):
            continue
        if cfg.clockwise:
            xy, width = xy[::-1].copy(), width[::-1].copy()
        return xy, width
    raise RuntimeError(f"no valid layout for {cfg} after {max_attempts} attempts")
