"""Track geometry: real circuits (TUMFTM CSVs), built-in procedural circuits, the racing line
and fast batched geometry queries. Entry point: `load_track(name)`."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from pia.track.catalog import (
    BUILTIN_LAYOUTS,
    BUILTIN_SPLITS,
    MIN_EPISODE_S,
    OVAL_NAME,
    PAPER_CODES,
    SPLITS,
    builtin_track_names,
)
from pia.track.geometry import Projection, Raceline, Track
from pia.track.procedural import generate_layout, rounded_rectangle_points
from pia.track.tumftm import TrackFileError, read_centerline, read_raceline
from pia.track.validate import TrackGeometryError

__all__ = [
    "BUILTIN_SPLITS",
    "MIN_EPISODE_S",
    "PAPER_CODES",
    "SPLITS",
    "Projection",
    "Raceline",
    "Track",
    "TrackFileError",
    "TrackGeometryError",
    "builtin_track_names",
    "circle_track",
    "load_track",
    "resolve_tracks_dir",
    "stadium_track",
]

TRACKS_DIR_ENV = "PIA_TRACKS_DIR"


def circle_track(radius_m: float, width_m: float) -> Track:
    """Anticlockwise circle (see Track.circle)."""
    return _cached_circle(float(radius_m), float(width_m))


def stadium_track(straight_m: float, radius_m: float, width_m: float) -> Track:
    """Anticlockwise stadium (see Track.stadium)."""
    return _cached_stadium(float(straight_m), float(radius_m), float(width_m))


@lru_cache(maxsize=16)
def _cached_circle(radius_m: float, width_m: float) -> Track:
    return Track.circle(radius_m, width_m)


@lru_cache(maxsize=16)
def _cached_stadium(straight_m: float, radius_m: float, width_m: float) -> Track:
    return Track.stadium(straight_m, radius_m, width_m)


def resolve_tracks_dir(tracks_dir: str | Path | None) -> Path | None:
    """The TUMFTM folder: the argument, else $PIA_TRACKS_DIR, else None."""
    if tracks_dir is None:
        env = os.environ.get(TRACKS_DIR_ENV)
        if not env:
            return None
        tracks_dir = env
    return Path(tracks_dir)


def _tumftm_stems(folder: Path | None) -> list[str]:
    if folder is None or not (folder / "centerlines").is_dir():
        return []
    return sorted(p.stem for p in (folder / "centerlines").glob("*.csv"))


def load_track(name: str, tracks_dir: str | Path | None = None) -> Track:
    """A track by built-in name, paper code (BRN, MNZ, ...), TUMFTM stem or CSV path.

    Real circuits are read from tracks_dir (a copy of the TUMFTM racetrack-database with
    centerlines/ and racelines/), else from $PIA_TRACKS_DIR. Tracks are cached per process.
    """
    if not isinstance(name, str | Path):
        raise TypeError(f"track name must be a str or a path, got {type(name).__name__}")
    name = str(name)
    if name in BUILTIN_LAYOUTS or name == OVAL_NAME:
        return _builtin(name)
    path = Path(name)
    if path.suffix == ".csv":
        return _from_csv(str(path.resolve()))
    stem = PAPER_CODES.get(name.upper(), name) if name.upper() in PAPER_CODES else name
    folder = resolve_tracks_dir(tracks_dir)
    if folder is not None and not (folder / "centerlines").is_dir():
        given = "tracks_dir" if tracks_dir is not None else f"${TRACKS_DIR_ENV}"
        raise FileNotFoundError(
            f"track {name!r}: {given} {str(folder)!r} has no centerlines/ folder (expected a "
            "copy of the TUMFTM racetrack-database)"
        )
    stems = _tumftm_stems(folder)
    if stem in stems:
        return _from_tumftm(str(folder.resolve()), stem)
    if name.upper() in PAPER_CODES and folder is None:
        raise FileNotFoundError(
            f"track {name!r} (TUMFTM '{stem}') needs real data: pass tracks_dir=... or set "
            f"${TRACKS_DIR_ENV} to a copy of the TUMFTM racetrack-database (folders "
            "centerlines/ and racelines/)"
        )
    raise ValueError(
        f"unknown track {name!r}; choose a built-in track {builtin_track_names()}, a paper code "
        f"{sorted(PAPER_CODES)}, a TUMFTM stem {stems or '(no data folder found)'} "
        "or a path to a centerline .csv"
    )


@lru_cache(maxsize=64)
def _builtin(name: str) -> Track:
    if name == OVAL_NAME:
        pts = rounded_rectangle_points(1006.0, 201.0, 250.0, spacing_m=2.0)
        half = np.full(pts.shape[0], 15.3 / 2)
        return Track.from_centerline(name, pts, half, half, source="builtin")
    xy, width = generate_layout(BUILTIN_LAYOUTS[name])
    return Track.from_centerline(name, xy, 0.5 * width, 0.5 * width, source="builtin")


@lru_cache(maxsize=64)
def _from_tumftm(folder: str, stem: str) -> Track:
    base = Path(folder)
    csv = base / "centerlines" / f"{stem}.csv"
    xy, w_right, w_left = read_centerline(csv)
    return Track.from_centerline(stem, xy, w_right, w_left, source=str(base / stem), where=str(csv))


@lru_cache(maxsize=64)
def _from_csv(path: str) -> Track:
    xy, w_right, w_left = read_centerline(Path(path))
    return Track.from_centerline(Path(path).stem, xy, w_right, w_left, source=path, where=path)


def tumftm_raceline(stem: str, tracks_dir: str | Path | None = None) -> np.ndarray:
    """TUMFTM's own racing line (P, 2) for a stem, used to validate ours."""
    folder = resolve_tracks_dir(tracks_dir)
    if folder is None:
        raise FileNotFoundError(f"set ${TRACKS_DIR_ENV} or pass tracks_dir")
    return read_raceline(folder / "racelines" / f"{stem}.csv")
