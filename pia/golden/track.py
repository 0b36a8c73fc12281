"""Golden set `track`: the geometry of built-in tracks and the answers of its queries.

    golden/track/<name>.npz          the track as `load_track(name)` builds it: centreline
                                     (xy, s, heading, curvature, length), widths, borders,
                                     racing line (xy, s, heading, curvature, length, the
                                     centreline-s -> line-s map) and the ray corridor's gates
    golden/track/<name>_queries.npz  seeded query inputs (`in/...`) and the answers of
                                     Track.project (with and without a hint), widths_at,
                                     heading_at, ray_distances, raceline_curvature_ahead,
                                     contains and lap_crossing

`load_track_file(name)` builds a `Track` from the stored arrays alone (no spline, no
racing-line QP), so the env goldens run on exactly the stored geometry and a port loads
the track instead of reproducing the QP (ill-conditioned on the oval's straights: 1e-12 m
of noise on its input points moves the oval's racing line by ~4 cm). The queries run on
that track; the rays are the float64 NumPy walk (pia.track.corridor.walk_numpy), the
reference the float32 JAX kernel of `Track.ray_distances` is compared against.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from unittest import mock

import numpy as np

from pia.golden.compare import tolerance
from pia.golden.files import GOLDEN_DIR, GoldenFile, read_arrays

TRACKS = ("oval", "redwood", "hazel")
"""The oval and redwood (the env goldens' tracks: anticlockwise oval, clockwise road course)
and hazel (the shortest built-in, anticlockwise, two hairpins)."""

SEED = 20261216
"""Seed of the query inputs (offset by the track's index in TRACKS)."""
N_ON, N_START, N_OFF = 40, 8, 8
"""Query poses: uniform on the track, within 25 m of the start/finish line, off the track."""
WHEEL_OFFSETS_M = np.array([[1.6, 0.8], [1.6, -0.8], [-1.4, 0.8], [-1.4, -0.8]])
"""(4, 2) points around each pose for `contains` (along, left of the pose's yaw), metres."""

TWO_PI = 2.0 * np.pi


def geometry_arrays(track) -> dict[str, np.ndarray]:
    """Every array of a Track that the env and the queries use (float64, as built)."""
    arrays = {}
    for prefix, curve in (("centerline", track.centerline), ("raceline", track.raceline.curve)):
        arrays[f"{prefix}_xy"] = curve.xy
        arrays[f"{prefix}_s_m"] = curve.s_m
        arrays[f"{prefix}_heading_rad"] = curve.heading_rad
        arrays[f"{prefix}_curvature_1pm"] = curve.curvature_1pm
        arrays[f"{prefix}_length_m"] = np.float64(curve.length_m)
    arrays["width_left_m"] = track.width_left_m
    arrays["width_right_m"] = track.width_right_m
    arrays["left_border_xy"] = track.left_border_xy
    arrays["right_border_xy"] = track.right_border_xy
    arrays["raceline_map_center_s_m"] = track.raceline.center_s_m
    arrays["raceline_map_own_s_m"] = track.raceline.own_s_m
    arrays["gate_s_m"] = track.corridor.gate_s_m
    arrays["gate_left_xy"] = track.corridor.left_xy
    arrays["gate_right_xy"] = track.corridor.right_xy
    return {k: np.array(v, dtype=np.float64) for k, v in arrays.items()}


def track_from_arrays(name: str, a: dict[str, np.ndarray], source: str):
    """A Track from `geometry_arrays`: the stored curves as they are, nothing recomputed
    but what a Track derives lazily (borders, corridor, clearance grid), which are then
    the stored ones again (the test checks it)."""
    from pia.track.curves import ClosedCurve
    from pia.track.geometry import Raceline, Track

    def curve(prefix: str) -> ClosedCurve:
        return ClosedCurve(
            np.array(a[f"{prefix}_xy"]),
            np.array(a[f"{prefix}_heading_rad"]),
            np.array(a[f"{prefix}_curvature_1pm"]),
            float(a[f"{prefix}_length_m"]),
        )

    center = curve("centerline")
    line = Raceline(
        curve("raceline"),
        np.array(a["raceline_map_center_s_m"]),
        np.array(a["raceline_map_own_s_m"]),
        center.length_m,
    )
    return Track(
        name, center, np.array(a["width_left_m"]), np.array(a["width_right_m"]), line, source
    )


@lru_cache(maxsize=8)
def _cached(path: str):
    name = Path(path).stem
    return track_from_arrays(name, read_arrays(Path(path)), source=f"golden/track/{name}.npz")


def load_track_file(name: str, golden_dir: Path = GOLDEN_DIR):
    """The Track stored in golden/track/<name>.npz (cached per file; Tracks are immutable)."""
    return _cached(str(golden_dir / "track" / f"{name}.npz"))


# --- queries ----------------------------------------------------------------------------------


def query_inputs(track, seed: int) -> dict[str, np.ndarray]:
    """Seeded query inputs: poses on, near the start of and off the track, hints, arclengths
    and the observation's ray angles and look-ahead distances."""
    from pia.env import observation as ob

    rng = np.random.default_rng(seed)
    length = track.length_m
    on = rng.uniform(0.0, length, N_ON)
    start = np.mod(rng.uniform(-25.0, 25.0, N_START), length)
    s = np.concatenate([on, start, rng.uniform(0.0, length, N_OFF)])  # (N,)
    wl, wr = track.widths_at(s)
    inside = rng.uniform(-1.0, 1.0, N_ON + N_START)  # fraction of the half width, + = left
    n_in = inside.size
    d_in = np.where(inside >= 0.0, inside * (wl[:n_in] - 0.3), inside * (wr[:n_in] - 0.3))
    side = rng.choice([-1.0, 1.0], N_OFF)
    beyond = rng.uniform(0.5, 4.0, N_OFF)  # off the border; within the grid band (6 m)
    d_off = np.where(side > 0, wl[-N_OFF:] + beyond, -(wr[-N_OFF:] + beyond))
    d = np.concatenate([d_in, d_off])
    heading = track.heading_at(s)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    xy = track.centerline.point_at(s) + d[:, None] * normal
    yaw = np.mod(heading + rng.normal(0.0, 0.25, s.size) + np.pi, TWO_PI) - np.pi
    n = s.size
    # lap line: 6 steps across it forwards, 2 backwards (no lap), 4 elsewhere
    before = rng.uniform(0.1, 2.5, 6)
    prev = np.concatenate(
        [length - before, rng.uniform(0.1, 2.0, 2), rng.uniform(5.0, length - 5.0, 4)]
    )
    step = np.concatenate(
        [before + rng.uniform(0.1, 2.0, 6), -rng.uniform(2.1, 4.0, 2), rng.uniform(-3.0, 3.0, 4)]
    )
    return {
        "in/xy": xy,
        "in/yaw_rad": yaw,
        "in/s_hint_m": np.mod(s + rng.normal(0.0, 3.0, n), length),
        "in/s_query_m": rng.uniform(-50.0, length + 50.0, n),
        "in/ray_angles_rad": np.asarray(ob.RAY_ANGLES_RAD, dtype=np.float64),
        "in/max_ray_m": np.float64(ob.MAX_RAY_M),
        "in/raceline_s_m": rng.uniform(0.0, track.raceline.length_m, n),
        "in/curvature_ahead_m": np.asarray(ob.CURVATURE_AHEAD_M, dtype=np.float64),
        "in/wheels_xy": _wheels(xy, yaw),
        "in/lap_s_prev_m": prev,
        "in/lap_s_new_m": np.mod(prev + step, length),
    }


def _wheels(xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 4, 2) the WHEEL_OFFSETS_M points of each pose in world coordinates."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    along, left = WHEEL_OFFSETS_M[:, 0], WHEEL_OFFSETS_M[:, 1]
    return xy[:, None, :] + np.stack([c * along - s * left, s * along + c * left], axis=-1)


def queries(track, x: dict[str, np.ndarray], reference_rays: bool = False) -> dict:
    """The answers of the track's queries to inputs `x` (also what the test recomputes).

    `reference_rays`: the float64 NumPy walk instead of the float32 JAX kernel (the corridor
    walks in NumPy below SMALL_BATCH_RAYS rays; raised for this call only)."""
    from pia.track import corridor

    glob = track.project(x["in/xy"])
    hint = track.project(x["in/xy"], x["in/s_hint_m"])
    left, right = track.widths_at(x["in/s_query_m"])
    args = (x["in/xy"], x["in/yaw_rad"], x["in/ray_angles_rad"], float(x["in/max_ray_m"]))
    if reference_rays:
        with mock.patch.object(corridor, "SMALL_BATCH_RAYS", np.iinfo(np.int64).max):
            rays = track.ray_distances(*args)
    else:
        rays = track.ray_distances(*args)
    return {
        "project_s_m": glob.s_m,
        "project_offset_m": glob.center_offset_m,
        "project_raceline_s_m": glob.raceline_s_m,
        "project_raceline_offset_m": glob.raceline_offset_m,
        "hint_s_m": hint.s_m,
        "hint_offset_m": hint.center_offset_m,
        "hint_raceline_s_m": hint.raceline_s_m,
        "hint_raceline_offset_m": hint.raceline_offset_m,
        "width_left_at_m": left,
        "width_right_at_m": right,
        "heading_at_rad": track.heading_at(x["in/s_query_m"]),
        "ray_distances_m": rays,
        "raceline_curvature_ahead_1pm": track.raceline_curvature_ahead(
            x["in/raceline_s_m"], x["in/curvature_ahead_m"]
        ),
        "contains": track.contains(x["in/wheels_xy"]),
        "lap_crossing": track.lap_crossing(x["in/lap_s_prev_m"], x["in/lap_s_new_m"]),
    }


# --- tolerances -------------------------------------------------------------------------------

_BUILD = (
    "float64 NumPy (periodic spline by FFT, resampled to ~1 m): 1e-12 m of noise on the "
    "input points moves these by <= 6e-10 (measured on the three tracks), so last-ulp "
    "differences between NumPy builds pass and any change of the construction does not"
)
_LINE = (
    "the minimum-curvature QP (active set, float64): 1e-9 m of noise on the input points "
    "moves the road tracks' line by <= 6e-8 m, 1e-12 m by <= 3e-10 (measured); a port that "
    "solves the QP differently should load the line from this file"
)
_OVAL_LINE = (
    "the minimum-curvature QP is nearly flat along the oval's straights: 1e-12 m of noise "
    "on the input points moves the line by up to 4 cm (measured), so this only says the "
    "line is the same line; the env goldens and the queries use the stored line, and a "
    "port should load it"
)


def geometry_tolerances(name: str) -> dict[str, dict]:
    """Tolerances of `load_track(name)` against the stored geometry (measured: 1e-12 m of
    noise on the input points, four seeds, moves the centreline arrays by <= 6e-10, the road
    tracks' line by <= 3e-10 and the oval's line by 3.9 cm in xy, 1.8e-4 rad in heading,
    1.1e-5 1/m in curvature, 5.3e-6 m in s)."""
    line = _OVAL_LINE if name == "oval" else _LINE
    # (atol of xy, of s and length, of heading, of curvature) per curve
    sizes = {"centerline": (1e-8, 1e-8, 1e-9, 1e-9, _BUILD)}
    sizes["raceline"] = (
        (0.1, 1e-4, 1e-3, 1e-4, line) if name == "oval" else (1e-6, 1e-6, 1e-7, 1e-8, line)
    )
    t = {}
    for prefix, (xy, s, heading, curvature, why) in sizes.items():
        t[f"{prefix}_xy"] = tolerance(xy, 0.0, "m", why)
        t[f"{prefix}_s_m"] = tolerance(s, 0.0, "m", why + "; s = k length / M")
        t[f"{prefix}_heading_rad"] = tolerance(heading, 0.0, "rad", why, period=TWO_PI)
        t[f"{prefix}_curvature_1pm"] = tolerance(curvature, 0.0, "1/m", why)
        t[f"{prefix}_length_m"] = tolerance(s, 0.0, "m", why)
    t["width_left_m"] = tolerance(1e-9, 0.0, "m", _BUILD)
    t["width_right_m"] = tolerance(1e-9, 0.0, "m", _BUILD)
    t["left_border_xy"] = tolerance(1e-8, 0.0, "m", _BUILD)
    t["right_border_xy"] = tolerance(1e-8, 0.0, "m", _BUILD)
    t["raceline_map_center_s_m"] = tolerance(1e-8, 0.0, "m", _BUILD + "; centreline s")
    t["raceline_map_own_s_m"] = tolerance(sizes["raceline"][1], 0.0, "m", line)
    gates = (
        "gates sit on centreline grid points chosen from the border curvature (chords within "
        "2.5 cm of the border); built from float64 arrays good to ~1e-10 m"
    )
    t["gate_s_m"] = tolerance(1e-8, 0.0, "m", gates)
    t["gate_left_xy"] = tolerance(1e-8, 0.0, "m", gates)
    t["gate_right_xy"] = tolerance(1e-8, 0.0, "m", gates)
    return t


_PROJECT = (
    "three Newton steps on the stored 1 m grid (position and heading interpolated linearly, "
    "the Frenet metric 1 - curvature offset), float64 NumPy; the stored answers are within "
    "6e-8 m in s and 2e-9 m in offset of the converged projection (measured against 30 "
    "steps), so a port that projects onto the same interpolated grid to convergence passes. "
    "Projecting onto the polyline's segments instead is a different curve (~mm)"
)
_INTERP = "linear interpolation of stored float64 arrays (periodic in s)"


def query_tolerances() -> dict[str, dict]:
    t = {}
    for p in ("project", "hint"):
        t[f"{p}_s_m"] = tolerance(1e-5, 0.0, "m", _PROJECT)
        t[f"{p}_offset_m"] = tolerance(1e-6, 0.0, "m", _PROJECT)
        t[f"{p}_raceline_s_m"] = tolerance(1e-5, 0.0, "m", _PROJECT + "; racing line")
        t[f"{p}_raceline_offset_m"] = tolerance(1e-6, 0.0, "m", _PROJECT + "; racing line")
    t["width_left_at_m"] = tolerance(1e-9, 0.0, "m", _INTERP)
    t["width_right_at_m"] = tolerance(1e-9, 0.0, "m", _INTERP)
    t["heading_at_rad"] = tolerance(
        1e-9, 0.0, "rad", _INTERP + ", along the shorter way round", period=TWO_PI
    )
    t["ray_distances_m"] = tolerance(
        5e-3,
        0.0,
        "m",
        "stored: the float64 NumPy walk through the stored gates (0 off the track, capped at "
        "max_ray_m); Track.ray_distances' float32 JAX kernel is within 0.5 mm of it on these "
        "poses (1.3 mm on 64 other random poses per track, measured). A ray grazing a wall "
        "amplifies any difference",
    )
    t["raceline_curvature_ahead_1pm"] = tolerance(1e-10, 0.0, "1/m", _INTERP + " (racing line)")
    t["contains"] = tolerance(
        0, 0, "bool", "a decision: every wheel point is >= 1 mm from a border"
    )
    t["lap_crossing"] = tolerance(
        1e-12, 0.0, "fraction of the step", "linear in s over the step; NaN where no crossing"
    )
    return t


# --- the files --------------------------------------------------------------------------------

_GEOMETRY_UNITS = {
    "xy": ("m", ["point", "xy"], {"xy": ["x", "y"]}),
    "s_m": ("m", ["point"], None),
    "heading_rad": ("rad, direction of travel, atan2", ["point"], None),
    "curvature_1pm": ("1/m, + = left turn", ["point"], None),
    "length_m": ("m", [], None),
}


def _geometry_info(arrays: dict) -> dict[str, dict]:
    info = {}
    for k in arrays:
        for suffix, (unit, axes, labels) in _GEOMETRY_UNITS.items():
            if k.endswith(suffix):
                info[k] = {"unit": unit, "axes": axes} | ({"labels": labels} if labels else {})
                break
    for k in ("width_left_m", "width_right_m"):
        info[k] = {"unit": "m, from the centreline, on its grid", "axes": ["point"]}
    return info


def build() -> list[GoldenFile]:
    from pia.track import BUILTIN_SPLITS, OVAL_NAME, load_track
    from pia.track.catalog import BUILTIN_LAYOUTS
    from pia.track.raceline import RacelineConfig

    assert OVAL_NAME in TRACKS and "redwood" in BUILTIN_SPLITS["Test"]
    files = []
    for i, name in enumerate(TRACKS):
        built = load_track(name)
        arrays = geometry_arrays(built)
        recipe = (
            "pia.track._builtin: rounded_rectangle_points(1006, 201, 250, spacing_m=2), "
            "half width 7.65 m"
            if name == OVAL_NAME
            else {"layout": BUILTIN_LAYOUTS[name].__dict__}
        )
        files.append(GoldenFile(
            path=f"track/{name}",
            description=(
                f"built-in track {name!r} as load_track builds it: centreline on a ~1 m grid "
                "(s = 0 at the start/finish line, driving order, + = left), widths, borders, "
                "the minimum-curvature racing line with its centreline-s -> line-s map (the "
                "hint of the line projection) and the ray corridor's gates. No inputs: load "
                "it (pia.golden.track.load_track_file) instead of rebuilding it"
            ),
            arrays=arrays,
            inputs=(),
            tolerances=geometry_tolerances(name),
            case={
                "track": name,
                "recipe": recipe,
                "raceline_config": RacelineConfig().__dict__,
                "conventions": "s along travel from the start/finish line; offsets and "
                "widths + to the left of travel; curvature + for a left turn; headings "
                "atan2(dy, dx) in [-pi, pi]; borders = centreline +- width * left normal",
            },
            array_info=_geometry_info(arrays),
        ))  # fmt: skip
        track = track_from_arrays(name, arrays, f"golden/track/{name}.npz")
        x = query_inputs(track, SEED + i)
        out = queries(track, x, reference_rays=True)
        _check_margins(track, x["in/wheels_xy"])
        files.append(GoldenFile(
            path=f"track/{name}_queries",
            description=(
                f"queries on the stored track golden/track/{name}.npz: projections of "
                f"{N_ON} poses on the track, {N_START} near the start/finish line and {N_OFF} "
                "off it (without and with a hint s), widths and heading at arclengths, the "
                "observation's 11 rays, racing-line curvature ahead, the inside test of four "
                "points per pose and the lap-line crossing of 12 steps"
            ),
            arrays={**x, **out},
            inputs=tuple(x),
            tolerances=query_tolerances(),
            case={
                "track_file": f"track/{name}.npz",
                "seed": SEED + i,
                "calls": {
                    "project_*": "track.project(in/xy)",
                    "hint_*": "track.project(in/xy, s_hint_m=in/s_hint_m)",
                    "width_*_at_m": "track.widths_at(in/s_query_m)",
                    "heading_at_rad": "track.heading_at(in/s_query_m)",
                    "ray_distances_m": "track.ray_distances(in/xy, in/yaw_rad, "
                    "in/ray_angles_rad, in/max_ray_m) (float64 walk)",
                    "raceline_curvature_ahead_1pm": "track.raceline_curvature_ahead("
                    "in/raceline_s_m, in/curvature_ahead_m)",
                    "contains": "track.contains(in/wheels_xy)",
                    "lap_crossing": "track.lap_crossing(in/lap_s_prev_m, in/lap_s_new_m)",
                },
            },
            array_info=_query_info(),
        ))  # fmt: skip
    return files


def _check_margins(track, wheels_xy: np.ndarray) -> None:
    """The inside test is a decision: no wheel point within 1 mm of a border, where the
    last bits of a port's projection could flip it."""
    flat = wheels_xy.reshape(-1, 2)
    s, d = track.centerline.locate(flat, track.centerline.nearest_s(flat), iterations=8)
    wl, wr = track.widths_at(s)
    margin = np.minimum(np.abs(wl - d), np.abs(d + wr)).min()
    if margin < 1e-3:
        raise RuntimeError(f"a wheel point is {margin:.2g} m from a border: change SEED")


def _query_info() -> dict[str, dict]:
    pose = {"axes": ["pose"]}
    return {
        "in/xy": {"unit": "m", "axes": ["pose", "xy"], "labels": {"xy": ["x", "y"]}},
        "in/yaw_rad": {"unit": "rad", **pose},
        "in/s_hint_m": {"unit": "m", **pose},
        "in/s_query_m": {"unit": "m (any real; wraps)", **pose},
        "in/ray_angles_rad": {"unit": "rad, relative to the yaw, + = left", "axes": ["ray"]},
        "in/max_ray_m": {"unit": "m", "axes": []},
        "in/raceline_s_m": {"unit": "m on the racing line", **pose},
        "in/curvature_ahead_m": {"unit": "m", "axes": ["distance"]},
        "in/wheels_xy": {
            "unit": "m",
            "axes": ["pose", "point", "xy"],
            "labels": {"xy": ["x", "y"]},
        },
        "in/lap_s_prev_m": {"unit": "m", "axes": ["step"]},
        "in/lap_s_new_m": {"unit": "m", "axes": ["step"]},
        **{
            f"{p}_{q}": {"unit": "m", **pose}
            for p in ("project", "hint")
            for q in ("s_m", "offset_m", "raceline_s_m", "raceline_offset_m")
        },
        "width_left_at_m": {"unit": "m", **pose},
        "width_right_at_m": {"unit": "m", **pose},
        "heading_at_rad": {"unit": "rad", **pose},
        "ray_distances_m": {"unit": "m", "axes": ["pose", "ray"]},
        "raceline_curvature_ahead_1pm": {"unit": "1/m", "axes": ["pose", "distance"]},
        "contains": {"unit": "bool", "axes": ["pose", "point"]},
        "lap_crossing": {"unit": "fraction of the step, NaN = none", "axes": ["step"]},
    }
