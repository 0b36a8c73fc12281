"""Built-in circuits: the catalogue, determinism, and that every layout is a plausible,
valid circuit (length, width, corner radii, no self-intersection, non-crossing borders,
racing line inside the borders)."""

import numpy as np
import pytest

from pia.track import BUILTIN_SPLITS, SPLITS, builtin_track_names, load_track
from pia.track.catalog import BUILTIN_LAYOUTS
from pia.track.procedural import generate_layout

NAMES = builtin_track_names()
FAST = ("hazel", "oval")  # checked in the default tier; all of them with --slow


def test_catalogue_and_splits():
    assert len(NAMES) >= 18 and len(set(NAMES)) == len(NAMES)
    order = ["1T", "3T", "6T", "9T", "12T"]
    for small, big in zip(order, order[1:], strict=False):
        assert set(BUILTIN_SPLITS[small]) < set(BUILTIN_SPLITS[big])
        assert set(SPLITS[small]) < set(SPLITS[big])
    assert [len(SPLITS[k]) for k in order] == [1, 3, 6, 9, 12]
    assert len(BUILTIN_SPLITS["12T"]) == 12 and len(BUILTIN_SPLITS["15T"]) == 15
    assert set(BUILTIN_SPLITS["12T"]) < set(BUILTIN_SPLITS["15T"])
    assert not set(BUILTIN_SPLITS["Test"]) & set(BUILTIN_SPLITS["15T"])
    assert "oval" in BUILTIN_SPLITS["Test"] and len(BUILTIN_SPLITS["Test"]) == 3
    assert SPLITS["Test"] == ("IND", "RBR", "SIL")


def test_generator_is_deterministic():
    cfg = BUILTIN_LAYOUTS["hazel"]
    a, wa = generate_layout(cfg)
    b, wb = generate_layout(cfg)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(wa, wb)


def test_unknown_name_lists_choices():
    with pytest.raises(ValueError, match="alder"):
        load_track("no-such-track")


def border_problems(track) -> list[str]:
    """Independent validity check: each border point (every ~4 m) must be at its own
    station's width from the centerline and outside every other part of the track."""
    step = 4
    s = track.s_m
    half_l, half_r = track.width_left_m, track.width_right_m
    c = track.xy[::2]  # (C, 2) centerline every ~2 m
    sc = s[::2]
    wc = np.maximum(half_l, half_r)[::2]
    problems = []
    for name, border, own in (
        ("left", track.left_border_xy, half_l),
        ("right", track.right_border_xy, half_r),
    ):
        b = border[::step]
        sb = s[::step]
        d = np.linalg.norm(b[:, None, :] - c[None, :, :], axis=-1)  # (B, C)
        along = np.abs(sb[:, None] - sc[None, :])
        along = np.minimum(along, track.length_m - along)
        near = along < 3.0 * np.maximum(wc.max(), 10.0)
        # Folding: some centerline point near the own station is closer than the width.
        fold = near & (d < own[::step][:, None] - 0.05)
        # Crossing: a border point on or inside another part of the track (+1 m margin).
        cross = ~near & (d < wc[None, :] + 1.0)
        for what, bad in (("folds", fold), ("touches another part", cross)):
            if np.any(bad):
                i, j = np.argwhere(bad)[0]
                problems.append(
                    f"{track.name}: {name} border at s={sb[i]:.0f} m {what} "
                    f"(centerline s={sc[j]:.0f} m is {d[i, j]:.2f} m away)"
                )
    return problems


@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in NAMES]
)
def test_builtin_track_is_a_valid_circuit(name):
    track = load_track(name)
    assert 2000.0 <= track.length_m <= 6000.0, f"{name}: {track.length_m:.0f} m"
    width = track.width_left_m + track.width_right_m
    assert width.min() >= 10.0 - 1e-6 and width.max() <= 16.0 + 1e-6, f"{name}: width"
    radius = 1.0 / np.abs(track.curvature_1pm).max()
    assert radius > np.maximum(track.width_left_m, track.width_right_m).max(), name
    assert border_problems(track) == []
    proj = track.project(track.raceline.xy[::5], None)
    wl, wr = track.widths_at(proj.s_m)
    margin = np.minimum(wl - proj.center_offset_m, wr + proj.center_offset_m)
    assert margin.min() > 0.5, f"{name}: racing line {margin.min():.2f} m from a border"


@pytest.mark.slow
def test_builtin_variety():
    radii = []
    for name in NAMES:
        k = np.abs(load_track(name).curvature_1pm)
        radii.append(1.0 / k.max())
    assert min(radii) < 20.0, "no hairpin (radius ~15 m) among the built-in tracks"
    assert np.median(radii) < 30.0
