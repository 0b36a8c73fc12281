"""TUMFTM loader: malformed files fail with the file and the problem named; on the real
database (skipped without it) paper codes resolve, Suzuka's crossing is handled with the
hint, and our racing line stays within 2.5 m (mean) of TUMFTM's."""

import numpy as np
import pytest

from pia.track import TrackFileError, load_track, tumftm_raceline
from pia.track.tumftm import read_centerline

HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"


def write_loop(path, header=HEADER, n=40, edit=None):
    a = 2 * np.pi * np.arange(n) / n
    rows = [[100 * np.cos(t), 100 * np.sin(t), 5.0, 5.0] for t in a]
    if edit:
        edit(rows)
    path.write_text(header + "".join(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows))
    return path


def test_reads_a_valid_file(tmp_path):
    xy, w_right, w_left = read_centerline(write_loop(tmp_path / "ok.csv"))
    assert xy.shape == (40, 2) and np.all(w_right == 5.0) and np.all(w_left == 5.0)
    track = load_track(str(tmp_path / "ok.csv"))
    assert track.length_m == pytest.approx(2 * np.pi * 100, rel=1e-3)


@pytest.mark.parametrize(
    ("name", "header", "n", "edit", "message"),
    [
        ("header.csv", "# x,y,wr,wl\n", 40, None, "header must be"),
        ("short.csv", HEADER, 5, None, "5 points, at least 16"),
        ("nan.csv", HEADER, 40, lambda r: r[3].__setitem__(1, float("nan")), "NaN or inf at"),
        ("negative.csv", HEADER, 40, lambda r: r[7].__setitem__(3, -1.0), "w_tr_left_m must"),
        ("columns.csv", HEADER, 40, lambda r: r[2].pop(), "3 columns, expected 4"),
    ],
)
def test_malformed_csv_names_file_and_problem(tmp_path, name, header, n, edit, message):
    path = write_loop(tmp_path / name, header=header, n=n, edit=edit)
    with pytest.raises(TrackFileError, match=message) as err:
        load_track(str(path))
    assert name in str(err.value)


def test_text_cell_is_named(tmp_path):
    path = write_loop(tmp_path / "text.csv")
    lines = path.read_text().splitlines()
    lines[4] = "1.0,abc,5.0,5.0"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrackFileError, match="line 5 is not numeric"):
        read_centerline(path)


def test_real_track_needs_a_folder(monkeypatch):
    monkeypatch.delenv("PIA_TRACKS_DIR", raising=False)
    with pytest.raises(FileNotFoundError, match="PIA_TRACKS_DIR"):
        load_track("MNZ")


def raceline_distance_m(track, reference_xy) -> np.ndarray:
    """|lateral distance| from each TUMFTM raceline point to our racing line."""
    ours = track.raceline.curve
    _, offset = ours.locate(reference_xy, ours.nearest_s(reference_xy), iterations=4)
    return np.abs(offset)


@pytest.mark.parametrize(
    "stem",
    [
        "Spielberg",
        pytest.param("Monza", marks=pytest.mark.slow),
        pytest.param("Silverstone", marks=pytest.mark.slow),
        pytest.param("Catalunya", marks=pytest.mark.slow),
    ],
)
def test_raceline_close_to_tumftm(real_tracks_dir, stem):
    track = load_track(stem, real_tracks_dir)
    dist = raceline_distance_m(track, tumftm_raceline(stem, real_tracks_dir))
    assert dist.mean() <= 2.5, f"{stem}: mean lateral distance {dist.mean():.2f} m > 2.5 m"


def test_paper_codes_resolve(real_tracks_dir):
    assert load_track("RBR", real_tracks_dir) is load_track("Spielberg", real_tracks_dir)
    with pytest.raises(ValueError, match="paper code"):
        load_track("XYZ", real_tracks_dir)


def test_suzuka_crossing_keeps_the_branch(real_tracks_dir):
    track = load_track("Suzuka", real_tracks_dir)
    # The crossing: two stations far apart along the lap but close in the plane.
    xy = track.xy
    d = np.linalg.norm(xy[::5, None] - xy[None, ::5], axis=-1)
    along = np.abs(track.s_m[::5, None] - track.s_m[None, ::5])
    along = np.minimum(along, track.length_m - along)
    d[along < 200.0] = np.inf
    i, j = np.unravel_index(np.argmin(d), d.shape)
    assert d[i, j] < 5.0, "no crossing found"
    s_a, s_b = track.s_m[::5][i], track.s_m[::5][j]
    # Drive along branch a through the crossing with the hint: s must follow branch a.
    s_path = s_a + np.linspace(-20.0, 20.0, 41)
    pts = track.centerline.point_at(s_path)
    s_prev = s_path[0]
    for p, s_true in zip(pts, s_path, strict=True):
        s_prev = float(track.project(p[None], np.array([s_prev])).s_m[0])
        gap = (s_prev - s_true + track.length_m / 2) % track.length_m - track.length_m / 2
        assert abs(gap) < 0.05, f"left branch at s={s_true:.0f} (other branch s={s_b:.0f})"
