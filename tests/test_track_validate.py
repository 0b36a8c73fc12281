"""Impossible centerlines fail on load with a TrackGeometryError naming the input (file or
'array input') and the index/value; every case here used to load or fail deep in numpy."""

import numpy as np
import pytest

from pia.track import Track, TrackFileError, TrackGeometryError, load_track
from pia.track.procedural import _arc_path
from pia.track.validate import segment_crossings

HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"


def ring(n=60, radius=100.0):
    a = 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def build(pts, wr=5.0, wl=5.0, **kwargs):
    n = len(pts)
    wr = np.full(n, wr) if np.isscalar(wr) else wr
    wl = np.full(n, wl) if np.isscalar(wl) else wl
    return Track.from_centerline("t", pts, wr, wl, **kwargs)


def test_half_width_beyond_the_radius_is_a_fold():
    # Used to load: the inner border was a reversed 50 m circle, and the reference driver
    # reported a 12.3 s "best lap" after 139 m.
    with pytest.raises(TrackGeometryError, match=r"Track.circle.*250 m exceeds the curvature"):
        Track.circle(200.0, 500.0)


def test_two_metre_circle_is_too_short():
    # Used to fail in the env with numpy's "window shape cannot be larger than input array".
    with pytest.raises(TrackGeometryError, match=r"radius_m=2.0.*lap length 12.6 m, at least 50"):
        Track.circle(2.0, 3.0)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda p: np.stack([np.linspace(0, 100, 40), np.zeros(40)], 1), "lie on one line"),
        (lambda p: p[:10], "10 centerline points, at least 16"),
        (lambda p: p[:, :1], r"must be \(M, 2\), got \(60, 1\)"),
        (
            lambda p: np.vstack([p, p[:1]]),
            "points 60 and 0 coincide .*: the last point repeats the first; pass the loop open",
        ),
        (lambda p: np.insert(p, 8, p[7], axis=0), "points 7 and 8 coincide"),
        (lambda p: np.where(np.arange(60)[:, None] == 5, np.nan, p), "NaN or inf at index 5"),
        (lambda p: np.where(np.arange(60)[:, None] == 9, np.inf, p), "NaN or inf at index 9"),
        (lambda p: p.astype(str).astype(object) + "m", "centerline points must be numeric"),
    ],
)
def test_bad_points_are_named(edit, message):
    pts = edit(ring())
    with pytest.raises(TrackGeometryError, match=f"array input: .*{message}"):
        build(pts)


@pytest.mark.parametrize(
    ("wr", "wl", "message"),
    [
        (-5.0, 5.0, "width_right_m must be > 0, got -5 at index 0"),
        (5.0, 0.0, "width_left_m must be > 0, got 0 at index 0"),
        (np.r_[np.full(59, 5.0), np.nan], 5.0, "width_right_m has NaN or inf at index 59"),
        (np.full(59, 5.0), 5.0, r"width_right_m must be \(60,\) like the points, got \(59,\)"),
        (0.5, 0.5, "narrower than the car margin"),
    ],
)
def test_bad_widths_are_named(wr, wl, message):
    with pytest.raises(TrackGeometryError, match=f"array input: .*{message}"):
        build(ring(), wr, wl)


def test_overlapping_parts_are_found():
    # A stadium whose top straight dips to 30 m above the bottom one through 40 m-radius
    # turns: no border folds (18 m half-width), but the two corridors overlap by 6 m.
    q = np.pi / 2
    dent = [(40, q), (90, 0.0), (40, -q), (40, 0.0), (40, -q), (90, 0.0), (40, q)]
    pts = _arc_path([(400, 0.0), (100, np.pi), (100, 0.0), *dent, (100, 0.0), (100, np.pi)], 5.0)
    assert build(pts, 10.0, 10.0).length_m > 1600  # 10 m half-widths leave 10 m of grass
    with pytest.raises(TrackGeometryError, match="left border at s = 154.0 m .* crosses the left"):
        build(pts, 18.0, 18.0)


def test_a_bridge_is_allowed_but_overlap_is_not():
    t = 2 * np.pi * np.arange(200) / 200
    figure8 = np.stack([300 * np.sin(t), 150 * np.sin(2 * t)], 1)  # crosses itself at 90 deg
    track = build(figure8)
    assert track.length_m > 1500
    assert segment_crossings(track.xy[None]), "the figure 8 should cross itself"


def test_given_raceline_must_be_inside():
    pts = ring()
    with pytest.raises(TrackGeometryError, match="raceline_xy point 0 .* outside the borders"):
        build(pts, raceline_xy=ring(radius=120.0))
    with pytest.raises(TrackGeometryError, match="raceline_xy has NaN"):
        build(pts, raceline_xy=np.where(np.arange(60)[:, None] == 3, np.nan, pts))
    assert build(pts, raceline_xy=ring(radius=102.0)).raceline.length_m > 600


@pytest.mark.parametrize(
    ("args", "message"), [((np.nan, 12.0), "radius_m must be finite"), ((100.0, -1.0), "width_m")]
)
def test_analytic_sizes_are_checked(args, message):
    with pytest.raises(TrackGeometryError, match=message):
        Track.circle(*args)
    with pytest.raises(TrackGeometryError, match="straight_m must be finite and > 0"):
        Track.stadium(0.0, 60.0, 12.0)


def write(path, rows, header=HEADER):
    path.write_text(header + "".join(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows))
    return path


def test_file_geometry_errors_name_the_file(tmp_path):
    pts = ring(radius=200.0)
    rows = [[x, y, 250.0, 250.0] for x, y in pts]
    path = write(tmp_path / "fold.csv", rows)
    with pytest.raises(TrackGeometryError, match=r"fold\.csv: width_.* exceeds the curvature"):
        load_track(str(path))
    line = [[x, 0.0, 5.0, 5.0] for x in np.linspace(0, 500, 40)]
    with pytest.raises(TrackGeometryError, match=r"line\.csv: .*lie on one line"):
        load_track(str(write(tmp_path / "line.csv", line)))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (HEADER, "0 points, at least 16"),
        ("", "header must be .* got '<empty file>'"),
        ("# x_m,y_m\n" + "1.0,2.0\n" * 20, "header must be"),
        (HEADER + "1.0,2.0\n" * 20, "line 2 has 2 columns, expected 4"),
    ],
)
def test_truncated_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrackFileError, match=f"bad.csv: {message}"):
        load_track(str(path))


def test_segment_crossings_finds_a_crossing_through_a_vertex():
    bowtie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, -1.0], [0.0, 0.0], [-1.0, 1.0], [-1, -1]])
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert segment_crossings(square[None]) == []
    assert segment_crossings(np.array([[[0, 0], [2, 2], [2, 0], [0, 2]]], float)) == [
        ((0, 0), (0, 2))
    ]
    assert segment_crossings(bowtie[None])  # passes through its own vertex 0 == 3
