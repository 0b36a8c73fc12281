"""What makes a centerline unusable, checked before a `Track` is built from it.

Two stages. `centerline_input` checks the points and widths as given (shape, NaN/inf,
widths > 0, enough points, no repeated consecutive point, not all on one line).
`track_geometry` checks the resampled track (length, finite spline, borders that do not
fold: half-width below the curvature radius, border polylines that do not cross each other
except where the centerline itself crosses, a bridge as at Suzuka, and room for the car
beside the racing line). Each failure is a `TrackGeometryError` naming the input
(a file path, or 'array input') and the offending index and value, raised before any
racing line is optimised: without these checks a 250 m half-width on a 200 m circle loads
(its inner border is a reversed 50 m circle) and a 2 m circle fails deep in numpy.
"""

from __future__ import annotations

import numpy as np

MIN_POINTS = 16
"""Fewest centerline points: the periodic spline needs a handful per corner (TUMFTM files
have hundreds; the analytic circle uses >= 16)."""
MIN_LENGTH_M = 50.0
"""Shortest lap: long against one step at top speed (80 m/s x 0.04 s = 3.2 m; lap progress
unwraps s assuming less than half a lap per step), the 10 m speed-profile smoothing and
16 racing-line points."""
MIN_STEP_M = 1e-6
"""Consecutive points closer than this are one point repeated (as in the CSV loader)."""
COLLINEAR_RATIO = 1e-9
"""Points whose smaller principal extent is below this fraction of the larger lie on a line:
the loop encloses no area."""
PINCH_TOL_M = 0.5
"""A border may run backwards this far where the half-width slightly exceeds a hairpin's
radius (a pinch at the apex, not a fold): TUMFTM's Shanghai 0.31 m, Spa 0.20 m, Sochi 0.18 m,
Austin 0.07 m (their track limits include the kerbs). A 250 m half-width on a 200 m circle
runs back 314 m."""
CROSSING_MIN_SIN = 0.1
"""Centerline crossings flatter than ~6 deg are not exempted over more than 20 half-widths:
beyond that their corridors overlap along the track, not at a bridge."""


class TrackGeometryError(ValueError):
    """Centerline points or widths that cannot make a track; the message names the input
    (file or 'array input'), the index and the value."""


def centerline_input(
    points_xy: np.ndarray, width_right_m: np.ndarray, width_left_m: np.ndarray, where: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (M, 2) and widths (M,), (M,) as float64, or TrackGeometryError.

    `where` names the input in messages ('array input', a file path)."""
    pts = _as_float(points_xy, "centerline points", where)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise TrackGeometryError(f"{where}: centerline points must be (M, 2), got {pts.shape}")
    m = pts.shape[0]
    wr = _as_float(width_right_m, "width_right_m", where)
    wl = _as_float(width_left_m, "width_left_m", where)
    for name, w in (("width_right_m", wr), ("width_left_m", wl)):
        if w.shape != (m,):
            raise TrackGeometryError(
                f"{where}: {name} must be ({m},) like the points, got {w.shape}"
            )
    if m < MIN_POINTS:
        raise TrackGeometryError(f"{where}: {m} centerline points, at least {MIN_POINTS} needed")
    for name, arr in (("centerline points", pts), ("width_right_m", wr), ("width_left_m", wl)):
        bad = ~np.isfinite(arr)
        if np.any(bad):
            i = int(np.argwhere(bad)[0][0])
            raise TrackGeometryError(f"{where}: {name} has NaN or inf at index {i}: {arr[i]}")
    for name, w in (("width_right_m", wr), ("width_left_m", wl)):
        if np.any(w <= 0.0):
            i = int(np.argmax(w <= 0.0))
            raise TrackGeometryError(f"{where}: {name} must be > 0, got {w[i]:g} at index {i}")
    step = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)  # (M,) i -> i+1, cyclic
    if np.any(step < MIN_STEP_M):
        i = int(np.argmax(step < MIN_STEP_M))
        j = (i + 1) % m
        what = ": the last point repeats the first; pass the loop open" if j == 0 else ""
        raise TrackGeometryError(f"{where}: points {i} and {j} coincide at {pts[i].tolist()}{what}")
    extent = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)  # (2,) principal extents
    if extent[1] <= COLLINEAR_RATIO * extent[0]:
        raise TrackGeometryError(
            f"{where}: the {m} centerline points lie on one line: the loop encloses no area"
        )
    return pts, wr, wl


def raceline_input(raceline_xy: np.ndarray, where: str) -> np.ndarray:
    """A given racing line (P, 2) as float64: shape, >= MIN_POINTS, finite, no repeats."""
    line = _as_float(raceline_xy, "raceline_xy", where)
    if line.ndim != 2 or line.shape[1] != 2 or line.shape[0] < MIN_POINTS:
        raise TrackGeometryError(
            f"{where}: raceline_xy must be (P, 2) with P >= {MIN_POINTS}, got {line.shape}"
        )
    bad = ~np.isfinite(line)
    if np.any(bad):
        i = int(np.argwhere(bad)[0][0])
        raise TrackGeometryError(f"{where}: raceline_xy has NaN or inf at index {i}")
    step = np.linalg.norm(np.roll(line, -1, axis=0) - line, axis=1)
    if np.any(step < MIN_STEP_M):
        i = int(np.argmax(step < MIN_STEP_M))
        raise TrackGeometryError(
            f"{where}: raceline_xy points {i} and {(i + 1) % len(line)} coincide"
        )
    return line


def raceline_inside(
    line_xy: np.ndarray, offset_m: np.ndarray, wl_m: np.ndarray, wr_m: np.ndarray, where: str
) -> None:
    """TrackGeometryError if a given racing-line point (offset (P,) from the centerline,
    widths (P,) there) lies outside the borders (1 cm tolerance for rounding in files)."""
    out = (offset_m > wl_m + 0.01) | (offset_m < -wr_m - 0.01)
    if np.any(out):
        i = int(np.argmax(out))
        raise TrackGeometryError(
            f"{where}: raceline_xy point {i} {line_xy[i].tolist()} is {offset_m[i]:+.2f} m from "
            f"the centerline, outside the borders (-{wr_m[i]:.2f}, +{wl_m[i]:.2f}) m"
        )


def track_geometry(
    xy: np.ndarray,
    curvature_1pm: np.ndarray,
    length_m: float,
    width_left_m: np.ndarray,
    width_right_m: np.ndarray,
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    input_xy: np.ndarray,
    where: str,
    margin_m: float | None = None,
) -> None:
    """TrackGeometryError unless the resampled track (M grid points) is a usable circuit.

    Args:
        xy, curvature_1pm: (M, 2), (M,) the centerline grid and its signed curvature, 1/m.
        length_m: lap length. width_left_m, width_right_m: (M,) on the grid.
        left_xy, right_xy: (M, 2) the borders. input_xy: (P, 2) the given points (messages
            name the nearest one). margin_m: the racing line's distance from each border
            (None: no line is optimised, no room needed).
    """
    ds = length_m / xy.shape[0]
    s = np.arange(xy.shape[0]) * ds

    def near(i: int) -> str:
        k = int(np.argmin(np.sum((input_xy - xy[i]) ** 2, axis=1)))
        return f"s = {s[i]:.1f} m (near input point {k})"

    if not length_m >= MIN_LENGTH_M:
        raise TrackGeometryError(
            f"{where}: lap length {length_m:.3g} m, at least {MIN_LENGTH_M:g} m needed"
        )
    for name, arr in (("centerline", xy), ("curvature", curvature_1pm)):
        bad = ~np.isfinite(arr)
        if np.any(bad):
            i = int(np.argwhere(bad)[0][0])
            raise TrackGeometryError(f"{where}: the spline's {name} is not finite at {near(i)}")
    # A border folds where the half-width on the inside of a turn reaches the curvature
    # radius: its offset curve x + w n has speed (1 - k w) along the centerline (k > 0 left).
    pinch = np.zeros((2, xy.shape[0]), dtype=bool)  # (side, M) inside a tolerated pinch
    for side, (name, speed, w) in enumerate(
        (
            ("width_left_m", 1.0 - curvature_1pm * width_left_m, width_left_m),
            ("width_right_m", 1.0 + curvature_1pm * width_right_m, width_right_m),
        )
    ):
        for start, stop in _runs(speed <= 0.0):
            run = np.arange(start, stop) % xy.shape[0]
            back_m = -float(np.sum(speed[run])) * ds
            if back_m > PINCH_TOL_M:
                i = int(run[np.argmin(speed[run])])
                raise TrackGeometryError(
                    f"{where}: {name} {w[i]:.3g} m exceeds the curvature radius "
                    f"{1.0 / abs(curvature_1pm[i]):.3g} m at {near(i)}: the border folds "
                    f"over itself (runs {back_m:.3g} m backwards, {PINCH_TOL_M:g} m allowed)"
                )
            pinch[side, np.arange(start - 3, stop + 3) % xy.shape[0]] = True
    if margin_m is not None:
        room = width_left_m + width_right_m - 2.0 * margin_m
        if np.any(room < 0.0):
            i = int(np.argmin(room))
            raise TrackGeometryError(
                f"{where}: track {width_left_m[i] + width_right_m[i]:.3g} m wide at {near(i)}, "
                f"narrower than the car margin 2 x {margin_m:.2f} m"
            )
    crossing = border_crossing(
        xy, s, length_m, left_xy, right_xy, width_left_m, width_right_m, pinch
    )
    if crossing is not None:
        (side_a, i), (side_b, j) = crossing
        raise TrackGeometryError(
            f"{where}: the {side_a} border at {near(i)} crosses the {side_b} border at "
            f"{near(j)}: parts of the track overlap"
        )


def border_crossing(
    xy: np.ndarray,
    s_m: np.ndarray,
    length_m: float,
    left_xy: np.ndarray,
    right_xy: np.ndarray,
    width_left_m: np.ndarray,
    width_right_m: np.ndarray,
    pinch: np.ndarray | None = None,
) -> tuple[tuple[str, int], tuple[str, int]] | None:
    """The first pair of crossing border segments ((side, index), (side, index)) that no
    centerline crossing explains, else None. pinch (2, M): segments of the (left, right)
    border inside a tolerated pinch, whose small loop crosses itself.

    At a bridge (the centerline crosses itself at angle theta) the borders of the two
    branches cross within 2 w / sin(theta) of the crossing along each branch (w the
    largest half-width); those crossings are allowed, every other one is an overlap."""
    m = xy.shape[0]
    w_max = float(max(width_left_m.max(), width_right_m.max()))
    exempt = []  # (s_a, s_b, reach) per centerline crossing
    for i, j in segment_crossings(xy[None]):
        ti = np.roll(xy, -1, axis=0)[i[1]] - xy[i[1]]
        tj = np.roll(xy, -1, axis=0)[j[1]] - xy[j[1]]
        sin = abs(ti[0] * tj[1] - ti[1] * tj[0]) / (np.linalg.norm(ti) * np.linalg.norm(tj))
        exempt.append((s_m[i[1]], s_m[j[1]], 2.0 * w_max / max(sin, CROSSING_MIN_SIN) + 2.0))
    sides = ("left", "right")
    for a, b in segment_crossings(np.stack([left_xy, right_xy])):
        if pinch is not None and a[0] == b[0] and pinch[a] and pinch[b]:
            continue
        sa, sb = s_m[a[1]], s_m[b[1]]
        explained = False
        for s1, s2, reach in exempt:
            d1a, d2a = _cyclic(sa - s1, length_m), _cyclic(sa - s2, length_m)
            d1b, d2b = _cyclic(sb - s1, length_m), _cyclic(sb - s2, length_m)
            if (d1a <= reach and d2b <= reach) or (d2a <= reach and d1b <= reach):
                explained = True
                break
        if not explained:
            return (sides[a[0]], int(a[1]) % m), (sides[b[0]], int(b[1]) % m)
    return None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in a cyclic mask (M,); stop may exceed M."""
    m = mask.shape[0]
    if mask.all():
        return [(0, m)]
    shift = int(np.argmin(mask))  # a False entry: no run wraps past it
    rolled = np.r_[False, np.roll(mask, -shift), False].astype(np.int8)
    edges = np.flatnonzero(np.diff(rolled))
    return [(int(a) + shift, int(b) + shift) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _cyclic(ds: float, length_m: float) -> float:
    return abs((ds + 0.5 * length_m) % length_m - 0.5 * length_m)


def segment_crossings(loops: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Pairs ((loop, i), (loop, j)) of crossing or touching segments among closed polylines
    `loops` (L, M, 2) (segment i joins points i and i+1, cyclic), neighbours excluded.

    Segments are binned on a grid of cells as large as the longest segment, so each lies in
    at most 2 x 2 cells and only segments sharing a cell are tested: O(L M)."""
    n_loops, m, _ = loops.shape
    a = loops.reshape(-1, 2)  # (L M, 2) segment starts
    b = np.roll(loops, -1, axis=1).reshape(-1, 2)  # (L M, 2) segment ends
    loop = np.repeat(np.arange(n_loops), m)
    idx = np.tile(np.arange(m), n_loops)
    cell = max(float(np.max(np.linalg.norm(b - a, axis=1))), 1e-9)
    lo = np.floor((np.minimum(a, b) - a.min(axis=0)) / cell).astype(np.int64)  # (S, 2)
    hi = np.floor((np.maximum(a, b) - a.min(axis=0)) / cell).astype(np.int64)
    ncols = int(hi[:, 0].max()) + 2
    keys, segs = [], []
    for dx in (0, 1):
        for dy in (0, 1):
            ok = (lo[:, 0] + dx <= hi[:, 0]) & (lo[:, 1] + dy <= hi[:, 1])
            keys.append((lo[ok, 1] + dy) * ncols + lo[ok, 0] + dx)
            segs.append(np.flatnonzero(ok))
    key, seg = np.concatenate(keys), np.concatenate(segs)
    order = np.argsort(key, kind="stable")
    key, seg = key[order], seg[order]
    first = np.searchsorted(key, key, side="left")
    group = np.arange(key.size) - first  # position within its cell
    p, q = [], []
    for k in range(1, int(group.max()) + 1 if key.size else 1):
        e = np.flatnonzero(group >= k)  # entries with a k-th predecessor in their cell
        p.append(seg[e - k])
        q.append(seg[e])
    if not p:
        return []
    p, q = np.concatenate(p), np.concatenate(q)
    same = loop[p] == loop[q]
    gap = np.abs(idx[p] - idx[q])
    keep = ~(same & ((gap <= 1) | (gap >= m - 1)))
    p, q = p[keep], q[keep]
    hit = _proper_crossing(a[p], b[p], a[q], b[q])
    pairs = sorted({(min(x, y), max(x, y)) for x, y in zip(p[hit], q[hit], strict=True)})
    return [((int(loop[x]), int(idx[x])), (int(loop[y]), int(idx[y]))) for x, y in pairs]


def _proper_crossing(a1, b1, a2, b2) -> np.ndarray:
    """(K,) True where segment a1-b1 meets a2-b2 (orientation test; touching counts, so a
    crossing through a shared grid point is found; collinear overlaps are not tested)."""

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    d1, d2 = orient(a2, b2, a1), orient(a2, b2, b1)
    d3, d4 = orient(a1, b1, a2), orient(a1, b1, b2)
    collinear = (d1 == 0.0) & (d2 == 0.0)
    return (d1 * d2 <= 0.0) & (d3 * d4 <= 0.0) & ~collinear


def _as_float(value, name: str, where: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TrackGeometryError(f"{where}: {name} must be numeric ({err})") from None
