"""Golden tracks (golden/track/, `cli.py golden track --regen`): `load_track` still builds
the stored geometry; the Track loaded from the file is that geometry bit for bit (so the env
goldens and a port can use the file instead of the racing-line QP); and the track queries
(projection, widths, heading, rays, curvature ahead, inside test, lap line) answer the
stored inputs as stored."""

from __future__ import annotations

import numpy as np
import pytest

from pia import golden
from pia.golden import track as gt
from pia.track import load_track


@pytest.mark.parametrize("name", gt.TRACKS)
def test_load_track_builds_the_stored_geometry(name):
    meta, stored = golden.load(f"track/{name}")
    assert meta["case"]["track"] == name
    built = gt.geometry_arrays(load_track(name))
    report = golden.compare_file(meta, stored, built)
    assert report is None, report


@pytest.mark.parametrize("name", gt.TRACKS)
def test_the_track_file_is_the_track_bit_for_bit(name):
    """Everything a Track derives (borders, the rays' gates) comes out of the stored curves
    as stored: the file alone fixes the env's geometry."""
    _, stored = golden.load(f"track/{name}")
    again = gt.geometry_arrays(gt.load_track_file(name))
    assert golden.files.changed_arrays(stored, again) == []


@pytest.mark.parametrize("name", gt.TRACKS)
def test_track_queries_match_golden(name):
    """The current queries (the rays by the float32 JAX kernel) against the stored answers
    (the rays by the float64 walk)."""
    meta, stored = golden.load(f"track/{name}_queries")
    assert meta["case"]["track_file"] == f"track/{name}.npz"
    inputs = {k: stored[k] for k in meta["inputs"]}
    got = gt.queries(gt.load_track_file(name), inputs)
    report = golden.compare_file(meta, stored, got)
    assert report is None, report
    assert stored["contains"].any() and not stored["contains"].all()
    assert (
        np.isfinite(stored["lap_crossing"][:6]).all()
        and np.isnan(stored["lap_crossing"][6:8]).all()
    )


def test_a_moved_pose_and_a_moved_racing_line_are_caught_where_they_are():
    meta, stored = golden.load("track/redwood_queries")
    inputs = {k: stored[k].copy() for k in meta["inputs"]}
    inputs["in/xy"][17] += [0.0, 0.01]  # 1 cm
    report = golden.compare_file(meta, stored, gt.queries(gt.load_track_file("redwood"), inputs))
    assert report is not None
    lines = {line.split(": ")[1]: line for line in report.splitlines()}
    assert "project_offset_m" in lines and "hint_s_m" in lines, report
    assert "first at index (17,) (pose 17)" in lines["project_offset_m"], report
    assert "(|diff| <= 1e-06 + 0 |golden| m)" in lines["project_offset_m"], report
    meta, geometry = golden.load("track/redwood")
    built = gt.geometry_arrays(load_track("redwood"))
    built["raceline_xy"][1234, 1] += 1e-5
    report = golden.compare_file(meta, geometry, built)
    assert report == (
        "golden/track/redwood.npz: raceline_xy: 1 of 8092 values out of tolerance (|diff| <= "
        f"1e-06 + 0 |golden| m); first at index (1234, 1) (point 1234, xy 1 (y)): got "
        f"{built['raceline_xy'][1234, 1]!r}, golden {geometry['raceline_xy'][1234, 1]!r} "
        "(|diff| 1e-05 > 1e-06); worst at index (1234, 1) (point 1234, xy 1 (y)): |diff| 1e-05"
    )
