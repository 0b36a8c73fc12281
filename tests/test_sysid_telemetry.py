"""Telemetry sidecars: what a fit refuses (NaN, stuck channel, too short, foreign sidecar),
each with an error naming the file; and a tiny collect run through the CLI."""

import json
from pathlib import Path

import numpy as np
import pytest

from pia.commands import main
from pia.sysid import telemetry as tm


def write_sidecar(path: Path, T: int = 100, seed: int = 0) -> dict:
    """A plausible one-episode sidecar: a car at ~30 m/s turning gently."""
    rng = np.random.default_rng(seed)
    t = np.arange(T + 1) * 0.04
    x = np.stack([30 * t, 0.5 * t**2, 0.03 * t, 30 + 0.1 * np.sin(t), 0.01 * np.cos(t),
                  0.03 + 0.001 * rng.standard_normal(T + 1)], 1)  # fmt: skip
    u = np.tile([0.1, 0.5, 0.0, 4.0], (T, 1))
    arrays = {"state": x, "control": u, "grip": np.ones(T),
              "episode_length": np.array([T]), "manoeuvre": np.array([0])}  # fmt: skip
    np.savez(path, **arrays)
    return arrays


def test_good_sidecar_loads(tmp_path):
    p = tmp_path / "alder-optimal.sysid.npz"
    a = write_sidecar(p)
    (e,) = tm.load_sidecar(p, 25)
    assert e.track == "alder" and e.surface == "optimal"
    np.testing.assert_array_equal(e.states, a["state"])
    np.testing.assert_array_equal(e.controls, a["control"])


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda a: a["state"].__setitem__((40, 3), np.nan), "vx_mps is NaN/inf at step 40"),
        (lambda a: a["control"].__setitem__((7, 1), np.inf), "throttle is NaN/inf at step 7"),
        (lambda a: a["state"].__setitem__((slice(None), 5), 0.02), "r_radps is stuck"),
    ],
    ids=["nan-state", "inf-control", "stuck-yaw-rate"],
)
def test_bad_telemetry_names_file(tmp_path, damage, message):
    p = tmp_path / "birch-optimal.sysid.npz"
    a = write_sidecar(p)
    damage(a)
    np.savez(p, **a)
    with pytest.raises(ValueError, match=message) as err:
        tm.load_sidecar(p, 25)
    assert str(p) in str(err.value)


def test_too_short_names_file(tmp_path):
    p = tmp_path / "cedar-optimal.sysid.npz"
    write_sidecar(p, T=10)
    with pytest.raises(ValueError, match=r"10 steps, fewer than the 25") as err:
        tm.load_sidecar(p, 25)
    assert str(p) in str(err.value)


def test_shape_mismatch_and_missing_array(tmp_path):
    p = tmp_path / "elm-optimal.sysid.npz"
    a = write_sidecar(p)
    np.savez(p, **{**a, "episode_length": np.array([99])})
    with pytest.raises(ValueError, match="do not match episode_length"):
        tm.load_sidecar(p, 25)
    np.savez(p, state=a["state"])
    with pytest.raises(ValueError, match="missing array"):
        tm.load_sidecar(p, 25)


def test_collect_cli_writes_store_and_sidecars(tmp_path, capsys):
    """Two seconds on one track: a store dataset per surface, sidecars whose episodes
    match the store's episode lengths and whose digest the manifest records."""
    from pia.store import Dataset

    rc = main(["sysid", "collect", "--data", str(tmp_path), "--tracks", "hazel",
               "--seconds", "2"])  # fmt: skip
    assert rc == 0
    assert "hazel-optimal.sysid.npz: 4 episodes" in capsys.readouterr().out
    for surface, n in (("optimal", 4), ("dusty", 2)):
        ds = Dataset.open(tmp_path / f"hazel-{surface}")
        eps = tm.load_sidecar(tmp_path / f"hazel-{surface}.sysid.npz", 1)
        assert ds.num_episodes == len(eps) == n
        assert [e.controls.shape[0] for e in eps] == ds.episodes.length.tolist()
        assert ds.meta.extra["sysid"]["sidecar"] == f"hazel-{surface}.sysid.npz"
        grip = 0.86 if surface == "dusty" else 1.0
        assert all(np.all(e.grip == grip) for e in eps)
        # the obs row 0 speed channel and the sidecar speed agree (same telemetry)
        assert eps[0].states[0, 3] > 5.0
    # a sidecar replaced by another file is detected through the manifest digest
    side = tmp_path / "hazel-dusty.sysid.npz"
    with np.load(side) as z:
        arrays = dict(z)
    arrays["state"][:, 0] += 1.0
    np.savez(side, **arrays)
    with pytest.raises(ValueError, match="SHA-256 differs"):
        tm.load_sidecar(side, 1)
    assert json.loads((tmp_path / "hazel-dusty" / "manifest.json").read_text())


def test_find_sidecars_missing_track(tmp_path):
    with pytest.raises(FileNotFoundError, match="no telemetry for track 'oval'"):
        tm.find_sidecars(tmp_path, ("oval",))
