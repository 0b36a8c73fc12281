"""pia.golden.compare, the one comparison behind every golden test: it passes what is within
tolerance, and a perturbed array fails with a report that names the file, the array, the
index (with axis names and labels), the values and the tolerance."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pia.golden import assert_match, compare, identical, tolerance

LABEL = "golden/x/file.npz"
INFO = {"states": {"axes": ["step", "car", "field"], "labels": {"field": ["X_m", "Y_m", "r"]}}}


def _golden():
    rng = np.random.default_rng(0)
    return {"states": rng.normal(size=(5, 2, 3)), "flags": np.zeros((5, 2), bool)}


def _tols(atol=1e-6):
    return {
        "states:position": tolerance(atol, 1e-9, "m", "test", last_axis=[0, 1]),
        "states:rate": tolerance(1e-9, 0.0, "rad/s", "test", last_axis=[2]),
        "flags": tolerance(0, 0, "bool", "a decision"),
    }


def test_equal_and_within_tolerance_pass():
    g = _golden()
    assert compare(g, {k: v.copy() for k, v in g.items()}, _tols(), LABEL) is None
    nudged = dict(g, states=g["states"] + 5e-7 * np.array([1.0, 1.0, 0.0]))
    assert compare(g, nudged, _tols(), LABEL, INFO) is None


def test_a_perturbed_array_names_file_array_index_values_and_tolerance():
    g = _golden()
    bad = dict(g, states=g["states"].copy())
    bad["states"][3, 1, 1] += 2e-6
    report = compare(g, bad, _tols(), LABEL, INFO)
    assert report is not None and report.count("\n") == 0, report
    assert report.startswith(f"{LABEL}: states:position: 1 of 20 values out of tolerance")
    assert "|diff| <= 1e-06 + 1e-09 |golden| m" in report
    assert "first at index (3, 1, 1) (step 3, car 1, field 1 (Y_m))" in report
    assert f"golden {g['states'][3, 1, 1]!r}" in report and "|diff| 2e-06 >" in report
    with pytest.raises(AssertionError, match=r"states:position: 1 of 20"):
        assert_match(g, bad, _tols(), LABEL, INFO)


def test_the_worst_value_is_reported_beside_the_first():
    g = _golden()
    bad = dict(g, states=g["states"].copy())
    bad["states"][1, 0, 2] += 1e-8
    bad["states"][4, 1, 2] += 1e-6
    report = compare(g, bad, _tols(), LABEL, INFO)
    assert "states:rate: 2 of 10 values" in report  # a part counts its own channels only
    assert "first at index (1, 0, 2)" in report and "worst at index (4, 1, 2)" in report


def test_exact_entries_nan_and_missing_arrays():
    g = _golden()
    flipped = dict(g, flags=g["flags"].copy())
    flipped["flags"][2, 0] = True
    assert "flags: 1 of 10 values out of tolerance (must be equal, bool)" in compare(
        g, flipped, _tols(), LABEL
    )
    laps = {"lap": np.array([np.nan, 55.0])}
    tol = {"lap": tolerance(1e-6, 0.0, "s", "NaN before a lap")}
    assert compare(laps, {"lap": np.array([np.nan, 55.0 + 1e-7])}, tol, LABEL) is None
    report = compare(laps, {"lap": np.array([54.0, 55.0])}, tol, LABEL)
    assert re.search(r"first at index \(0,\): got (np\.float64\()?54\.0\)?, golden", report)
    assert compare(g, {"flags": g["flags"]}, _tols(), LABEL).count("missing") == 2
    short = dict(g, states=g["states"][:4])
    assert "shape [4, 2, 3], golden [5, 2, 3]" in compare(g, short, _tols(), LABEL)


def test_parts_must_cover_the_last_axis_once():
    g = _golden()
    tols = _tols()
    del tols["states:rate"]
    assert "states: last-axis entries [2] have no tolerance" in compare(g, g, tols, LABEL)
    tols["states:again"] = tolerance(1, 0, "m", "test", last_axis=[1, 2])
    assert "have two tolerances" in compare(g, g, tols, LABEL)


def test_angles_compare_modulo_their_period_and_star_covers_the_rest():
    heading = {"h": np.array([np.pi, -1.0])}
    tol = {"h": tolerance(1e-9, 0.0, "rad", "angle", period=2 * np.pi)}
    assert compare(heading, {"h": np.array([-np.pi, -1.0])}, tol, LABEL) is None
    assert compare(heading, {"h": np.array([np.pi, -1.0 + 1e-6])}, tol, LABEL)
    params = {"w": np.ones(3, np.float32), "b": np.zeros(2, np.float32)}
    star = {"*": tolerance(1e-7, 0.0, "weight", "init")}
    assert compare(params, params, star, LABEL) is None
    report = compare(params, dict(params, b=np.array([0.0, 1e-6], np.float32)), star, LABEL)
    assert report.startswith(f"{LABEL}: b: 1 of 2") and "index (1,)" in report


def test_tolerance_entries_need_a_unit_and_a_reason():
    with pytest.raises(ValueError, match="reason must be a non-empty string"):
        tolerance(1e-6, 0.0, "m", " ")
    with pytest.raises(ValueError, match="atol must be a finite number"):
        compare({"a": np.zeros(1)}, {"a": np.zeros(1)}, {"a": {"atol": -1, "rtol": 0,
                "unit": "m", "reason": "r"}}, LABEL)  # fmt: skip


def test_identical_is_bitwise_with_nan_and_dtype():
    a = np.array([1.0, np.nan])
    assert identical(a, a.copy())
    assert not identical(a, a.astype(np.float32))
    assert not identical(a, np.array([1.0 + 1e-16 * 4, np.nan]))
    assert identical(np.array(["crash", ""]), np.array(["crash", ""]))
