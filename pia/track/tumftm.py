"""Loader for the TUMFTM racetrack-database CSVs (LGPL-3.0; read from a user folder, never
copied into this repository). Format: github.com/TUMFTM/racetrack-database.

centerlines/<Track>.csv: header `# x_m,y_m,w_tr_right_m,w_tr_left_m`, rows in driving order,
first point not repeated. racelines/<Track>.csv: header `# x_m,y_m`, same frame and order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

CENTERLINE_HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m"
RACELINE_HEADER = "# x_m,y_m"
MIN_POINTS = 16


class TrackFileError(ValueError):
    """A track CSV that cannot be used; the message names the file and the problem."""


def _read_csv(path: Path, header: str, columns: int) -> np.ndarray:
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        raise TrackFileError(f"{path}: file not found") from None
    except UnicodeDecodeError as err:
        raise TrackFileError(f"{path}: not an ASCII CSV ({err})") from None
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines or lines[0].replace(" ", "") != header.replace(" ", ""):
        got = lines[0] if lines else "<empty file>"
        raise TrackFileError(f"{path}: header must be '{header}', got '{got}'")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        if line.startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != columns:
            raise TrackFileError(
                f"{path}: line {number} has {len(cells)} columns, expected {columns}"
            )
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise TrackFileError(f"{path}: line {number} is not numeric: '{line}'") from None
    data = np.asarray(rows, dtype=np.float64).reshape(-1, columns)
    if data.shape[0] < MIN_POINTS:
        raise TrackFileError(f"{path}: {data.shape[0]} points, at least {MIN_POINTS} needed")
    bad = ~np.isfinite(data)
    if np.any(bad):
        row, col = np.argwhere(bad)[0]
        raise TrackFileError(f"{path}: NaN or inf at data row {row + 1}, column {col + 1}")
    step = np.linalg.norm(np.diff(np.vstack([data[:, :2], data[:1, :2]]), axis=0), axis=1)
    if np.any(step < 1e-6):
        raise TrackFileError(f"{path}: repeated point at data row {int(np.argmin(step)) + 1}")
    return data


def read_centerline(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centerline points (M, 2), width to the right (M,) and to the left (M,), metres.

    A closing row equal to the first one is dropped (the database stores open loops)."""
    data = _read_csv(path, CENTERLINE_HEADER, 4)
    if np.allclose(data[0, :2], data[-1, :2]):
        data = data[:-1]
    widths = data[:, 2:4]
    if np.any(widths <= 0.0):
        row, col = np.argwhere(widths <= 0.0)[0]
        name = ("w_tr_right_m", "w_tr_left_m")[col]
        raise TrackFileError(
            f"{path}: {name} must be positive, got {widths[row, col]} at data row {row + 1}"
        )
    return data[:, :2], data[:, 2], data[:, 3]


def read_raceline(path: Path) -> np.ndarray:
    """Racing-line points (P, 2), metres."""
    data = _read_csv(path, RACELINE_HEADER, 2)
    if np.allclose(data[0], data[-1]):
        data = data[:-1]
    return data
