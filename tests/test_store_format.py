"""The store's files: round trip, append, validation of bad input and bad files, and crash
safety under SIGKILL (reference/store.md)."""

from __future__ import annotations

import json
import mmap
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_store_helpers import ACT_DIM, OBS_DIM, episode, meta, write

from pia.store import Dataset, DatasetWriter, field_table

LENGTHS = [5, 1, 17, 40, 3, 9]


def test_round_trip_is_bit_identical_and_files_are_plain_npy(tmp_path):
    path = write(tmp_path / "d", LENGTHS, chunk=7, durable=True)  # chunk < episode: growths
    ds = Dataset.open(path)
    assert ds.num_episodes == len(LENGTHS)
    assert ds.num_transitions == sum(LENGTHS)
    for i, n in enumerate(LENGTHS):
        obs, action, reward = episode(0, i, n, 0)
        ep = ds.episode(i)
        np.testing.assert_array_equal(ep["obs"], obs)
        np.testing.assert_array_equal(ep["action"], action)
        np.testing.assert_array_equal(ep["reward"], reward)
        assert ep["terminated"] == (i % 3 == 2) and ep["truncated"] == (i % 3 != 2)
    expected = [episode(0, i, n, 0)[2].sum(dtype=np.float64) for i, n in enumerate(LENGTHS)]
    np.testing.assert_array_equal(ds.returns(), expected)
    assert isinstance(ds.obs.base, mmap.mmap) and not ds.obs.flags.writeable  # mapped, not read
    # After close, every file is an ordinary .npy with exactly the committed rows.
    rows = {"obs": sum(LENGTHS) + len(LENGTHS), "transition": sum(LENGTHS), "episode": len(LENGTHS)}
    for spec in field_table(ds.meta):
        arr = np.load(path / spec.file, allow_pickle=False)
        assert arr.shape == (rows[spec.axis], *spec.row_shape), spec.name
        assert arr.dtype == np.dtype(spec.dtype), spec.name
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["counts"] == {
        "episodes": 6,
        "transitions": sum(LENGTHS),
        "observations": rows["obs"],
    }
    assert {f["name"] for f in manifest["fields"]} == {s.name for s in field_table(ds.meta)}


def test_append_requires_equal_meta_and_continues(tmp_path):
    path = write(tmp_path / "d", LENGTHS[:2])
    with pytest.raises(ValueError, match="surface"):
        DatasetWriter(path, meta(surface="dusty"))
    with pytest.raises(ValueError, match="track_id"):
        DatasetWriter(path, meta(track="RBR"))
    with DatasetWriter(path, meta(), chunk_transitions=4) as w:
        w.add_episode(*episode(0, 2, 6, 0), terminated=True, truncated=False)
    ds = Dataset.open(path)
    assert ds.num_episodes == 3
    np.testing.assert_array_equal(ds.episode(2)["obs"], episode(0, 2, 6, 0)[0])
    np.testing.assert_array_equal(ds.episode(0)["obs"], episode(0, 0, LENGTHS[0], 0)[0])


def test_step_api_equals_add_episode_and_hides_open_episode(tmp_path):
    obs, action, reward = episode(0, 0, 12, 0)
    w = DatasetWriter(tmp_path / "live", meta())
    w.start_episode(obs[0])
    for t in range(12):
        w.add_step(action[t], reward[t], obs[t + 1])
    w.end_episode(terminated=True, truncated=False)
    w.start_episode(obs[0])
    w.add_step(action[0], reward[0], obs[1])
    reader = Dataset.open(tmp_path / "live")
    assert reader.num_episodes == 1  # the open episode is not committed
    ep = reader.episode(0)
    np.testing.assert_array_equal(ep["obs"], obs)
    np.testing.assert_array_equal(ep["action"], action)
    assert ep["terminated"]
    w.close()
    assert Dataset.open(tmp_path / "live").num_episodes == 1


def test_random_access_advice_reads_the_same_and_stale_temp_files_are_removed(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    a, b = Dataset.open(path, random_access=True), Dataset.open(path, random_access=False)
    np.testing.assert_array_equal(a.obs, b.obs)
    (path / ".manifest.abc.tmp").write_text("{")  # as a crash mid-commit leaves it
    with DatasetWriter(path, meta()):
        pass
    assert not list(path.glob(".manifest.*"))


def test_step_api_and_meta_reject_bad_input(tmp_path):
    with DatasetWriter(tmp_path / "d", meta()) as w:
        with pytest.raises(ValueError, match="obs0 shape"):
            w.start_episode(np.zeros(OBS_DIM + 1))
        w.start_episode(np.zeros(OBS_DIM))
        with pytest.raises(ValueError, match=r"add_step 0: action shape \(2,\)"):
            w.add_step(np.zeros(2), 0.0, np.zeros(OBS_DIM))
        with pytest.raises(RuntimeError, match="not ended"):
            w.start_episode(np.zeros(OBS_DIM))
    with pytest.raises(ValueError, match="obs_dim must be a positive int"):
        meta(obs_dim=0)
    with pytest.raises(ValueError, match="track_id must be a non-empty string"):
        meta(track="")
    with pytest.raises(ValueError, match="JSON-serialisable"):
        meta(extra={"x": object()})


def test_one_writer_at_a_time(tmp_path):
    with DatasetWriter(tmp_path / "d", meta()):
        with pytest.raises(RuntimeError, match="another DatasetWriter"):
            DatasetWriter(tmp_path / "d", meta())


@pytest.mark.parametrize(
    ("obs_shape", "act_shape", "rew_shape", "match"),
    [
        ((5, OBS_DIM), (5, ACT_DIM), (5,), "obs: shape"),
        ((6, OBS_DIM), (5, ACT_DIM + 1), (5,), "action: shape"),
        ((1, OBS_DIM), (0, ACT_DIM), (0,), "T >= 1"),
    ],
)
def test_writer_rejects_bad_shapes(tmp_path, obs_shape, act_shape, rew_shape, match):
    with DatasetWriter(tmp_path / "d", meta()) as w:
        with pytest.raises(ValueError, match=match):
            w.add_episode(
                np.zeros(obs_shape), np.zeros(act_shape), np.zeros(rew_shape), False, True
            )


def test_writer_rejects_non_finite_naming_field_and_index(tmp_path):
    obs, action, reward = episode(0, 0, 5, 0)
    obs[3, 4] = np.nan
    with DatasetWriter(tmp_path / "d", meta()) as w:
        with pytest.raises(ValueError, match=r"obs: 1 non-finite values, first at index \(3, 4\)"):
            w.add_episode(obs, action, reward, False, True)
        reward = reward.copy()
        reward[2] = np.inf
        with pytest.raises(ValueError, match="reward"):
            w.add_episode(episode(0, 0, 5, 0)[0], action, reward, False, True)
    assert Dataset.open(tmp_path / "d").num_episodes == 0


def test_refuses_directory_with_foreign_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="notes.txt"):
        DatasetWriter(tmp_path, meta())


def _corrupt_and_expect(path: Path, match: str) -> None:
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        Dataset.open(path)


def test_open_detects_truncated_field_file(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    size = os.path.getsize(path / "obs.npy")
    os.truncate(path / "obs.npy", size - 4)
    _corrupt_and_expect(path, "obs.npy: truncated")


def test_open_detects_dtype_and_shape_mismatch(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    reward = np.load(path / "reward.npy")
    np.save(path / "reward.npy", reward.astype(np.float64))
    _corrupt_and_expect(path, "reward.npy: array is float64")
    np.save(path / "reward.npy", reward[:-1])
    _corrupt_and_expect(path, "reward.npy: has 74 rows, manifest commits 75")


def test_open_detects_missing_file_and_bad_boundaries(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    start = np.load(path / "episode_trans_start.npy")
    start[3] += 1
    np.save(path / "episode_trans_start.npy", start)
    _corrupt_and_expect(path, r"episode_trans_start\[3\]")
    (path / "action.npy").unlink()
    _corrupt_and_expect(path, "action.npy: missing")


def test_open_detects_bad_manifest(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    good = (path / "manifest.json").read_text()
    (path / "manifest.json").write_text(good[:-20])
    _corrupt_and_expect(path, "malformed JSON")
    blob = json.loads(good)
    (path / "manifest.json").write_text(json.dumps({**blob, "schema_version": 99}))
    _corrupt_and_expect(path, "schema_version 99")
    blob["fields"][0]["dtype"] = "<f8"
    (path / "manifest.json").write_text(json.dumps(blob))
    _corrupt_and_expect(path, "field 'obs'")
    _corrupt_and_expect(tmp_path / "nowhere", "not a pia dataset")


# A writer child appends seeded episodes forever; the parent SIGKILLs it at random moments.
_CHILD = """
import sys
sys.path.insert(0, sys.argv[3])
from test_store_helpers import episode, meta
from pia.store import DatasetWriter
w = DatasetWriter(sys.argv[1], meta(), chunk_transitions=3000, chunk_episodes=3,
                  durable=sys.argv[4] == "1")
i = w.counts.episodes
print("ready", flush=True)
while True:
    n = 500 + (i * 379) % 4000
    w.add_episode(*episode(0, i, n, int(sys.argv[2])), terminated=i % 2 == 0,
                  truncated=i % 2 == 1)
    i += 1
"""


def test_sigkill_at_random_moments_keeps_every_committed_episode(tmp_path):
    path, seed = tmp_path / "crash", 11
    rng = np.random.default_rng(0)
    counts, seen = [], 0
    for kill in range(12):
        # Alternate fsync on/off: without fsync the child spends its time writing, so the
        # kills land inside writes more often (SIGKILL safety must not rest on fsync).
        args = [str(path), str(seed), str(Path(__file__).parent), str(kill % 2)]
        child = subprocess.Popen(
            [sys.executable, "-c", _CHILD, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert child.stdout.readline().strip() == "ready", child.stderr.read()
        time.sleep(rng.uniform(0.0, 0.15))
        child.send_signal(signal.SIGKILL)
        child.wait()
        assert child.returncode == -signal.SIGKILL
        ds = Dataset.open(path)
        assert ds.num_episodes >= seen
        for i in range(seen, ds.num_episodes):  # episodes committed since the last kill
            n = 500 + (i * 379) % 4000
            obs, action, reward = episode(0, i, n, seed)
            ep = ds.episode(i)
            np.testing.assert_array_equal(ep["obs"], obs, err_msg=f"episode {i}")
            np.testing.assert_array_equal(ep["action"], action, err_msg=f"episode {i}")
            np.testing.assert_array_equal(ep["reward"], reward, err_msg=f"episode {i}")
            assert ep["terminated"] == (i % 2 == 0)
        for i in rng.choice(ds.num_episodes, size=min(3, ds.num_episodes), replace=False):
            n = 500 + (i * 379) % 4000
            np.testing.assert_array_equal(ds.episode(i)["obs"], episode(0, i, n, seed)[0])
        seen = ds.num_episodes
        counts.append(seen)
    assert counts[-1] > counts[0], f"the child never committed between kills: {counts}"
