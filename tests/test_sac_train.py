"""The online SAC loop: schedule of updates, determinism, exact resume, dataset recording."""

import dataclasses

import gymnasium as gym
import jax
import numpy as np
import pytest

from pia.collect import EpisodeRecorder
from pia.sac.config import TINY
from pia.sac.train import TrainConfig, Trainer
from pia.store import Dataset, DatasetMeta, DatasetWriter

CFG = TINY


def _env(n=2, mode="NextStep"):
    return gym.make_vec(
        "Pendulum-v1",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode(mode)},
    )


def _pendulum_meta() -> DatasetMeta:
    return DatasetMeta(
        obs_layout="pendulum-v1",
        obs_dim=3,
        act_dim=1,
        action_semantics="torque-2nm",
        track_id="none",
        source_id="sac",
    )


def _same(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    )


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_update_schedule_and_replay_contents(mode):
    t = Trainer(_env(2, mode), CFG, TrainConfig(total_env_steps=400, seed=1))
    t.run()
    assert t.env_steps == 400
    # Updates start once 50 transitions exist: every vector step from env_steps 50 to 400
    # brings 2 transitions and utd 1 asks 2 updates for them.
    assert int(t.state.update_step) == 2 * len(range(50, 401, 2))
    # 2 cars x one 200-step episode: each emits 200 transitions, the n-1 = 2 last as flushed
    # tails with gamma^2 and gamma^1 (truncation bootstraps), the others with gamma^3.
    d = t.replay.data["discount"][: len(t.replay)]
    assert len(t.replay) == 400
    g = CFG.gamma
    values, counts = np.unique(d, return_counts=True)
    np.testing.assert_allclose(values, [g**3, g**2, g], rtol=1e-6)
    assert counts.tolist() == [396, 2, 2]
    assert [e["length"] for e in t.episodes] == [200, 200]


def test_utd_ratio_and_chunked_updates():
    half = Trainer(_env(), CFG, TrainConfig(total_env_steps=300, utd_ratio=0.5))
    half.run()
    assert int(half.state.update_step) == len(range(50, 301, 2))
    chunked = Trainer(_env(), CFG, TrainConfig(total_env_steps=300, updates_per_call=4))
    chunked.run()
    full = 2 * len(range(50, 301, 2))
    assert full - 4 < int(chunked.state.update_step) <= full


def test_same_seed_same_run():
    runs = []
    for _ in range(2):
        t = Trainer(_env(), CFG, TrainConfig(total_env_steps=200, seed=3))
        t.run()
        runs.append(t)
    assert _same(runs[0].state, runs[1].state)
    assert np.array_equal(runs[0].replay.data["obs"], runs[1].replay.data["obs"])


def test_resume_restores_everything_and_continues_identically(tmp_path):
    tcfg = TrainConfig(total_env_steps=200, seed=4)
    a = Trainer(_env(), CFG, tcfg)
    a.run(tmp_path / "ckpt")
    b = Trainer(_env(), CFG, dataclasses.replace(tcfg, total_env_steps=300))
    b.restore(tmp_path / "ckpt")
    assert _same(a.state, b.state)
    assert b.env_steps == 200 and len(b.replay) == len(a.replay) and b.episodes == a.episodes
    for k in a.replay.data:
        np.testing.assert_array_equal(
            a.replay.data[k][: len(a.replay)], b.replay.data[k][: len(b.replay)]
        )
    a._updates(8)
    b._updates(8)
    assert _same(a.state, b.state)  # same replay draws, same keys, same optimiser moments
    b.run()
    assert b.env_steps == 300


def test_restore_refuses_another_config(tmp_path):
    a = Trainer(_env(), CFG, TrainConfig(total_env_steps=60))
    a.run(tmp_path / "c")
    other = Trainer(_env(), dataclasses.replace(CFG, gamma=0.9), TrainConfig(total_env_steps=60))
    with pytest.raises(ValueError, match="config differs"):
        other.restore(tmp_path / "c")


def test_training_records_every_episode_to_the_store(tmp_path):
    meta = _pendulum_meta()
    with DatasetWriter(tmp_path / "d", meta) as w:
        t = Trainer(_env(), CFG, TrainConfig(total_env_steps=400), recorder=EpisodeRecorder(w, 2))
        t.run()
    ds = Dataset.open(tmp_path / "d")
    assert ds.num_episodes == len(t.episodes) == 2
    np.testing.assert_allclose(ds.returns(), [e["return"] for e in t.episodes], rtol=1e-5)
    # Actions are stored in env units (Pendulum: +-2 N m).
    acts = np.concatenate([ds.episode(i)["action"] for i in range(2)])
    assert np.abs(acts).max() > 1.0 and np.abs(acts).max() <= 2.0


def test_flush_open_keeps_every_env_step(tmp_path):
    """At the end of a generator run the open episodes are committed as truncated: the
    dataset then holds every transition SAC collected, not only finished episodes."""
    meta = _pendulum_meta()
    with DatasetWriter(tmp_path / "d", meta) as w:
        rec = EpisodeRecorder(w, 2)
        t = Trainer(_env(), CFG, TrainConfig(total_env_steps=500), recorder=rec)
        t.run()
        finished = rec.episodes_written
        rec.flush_open()
    ds = Dataset.open(tmp_path / "d")
    assert finished == 2 and ds.num_episodes == 4  # 2 x 200 finished + 2 open of 50
    assert sum(len(ds.episode(i)["action"]) for i in range(4)) == t.env_steps == 500
    tail = [ds.episode(i) for i in (2, 3)]
    assert all(e["truncated"] and not e["terminated"] for e in tail)
