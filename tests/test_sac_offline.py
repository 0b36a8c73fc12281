"""SAC+ODE phase 1: offline updates on a store dataset (Appendix F.8)."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from pia.collect import collect
from pia.sac import agent
from pia.sac.config import TINY
from pia.sac.offline import pretrain_offline
from pia.store import Dataset, DatasetMeta, DatasetWriter, TransitionSampler


def _dataset(tmp_path):
    meta = DatasetMeta(
        obs_layout="pendulum-v1",
        obs_dim=3,
        act_dim=1,
        action_semantics="torque-2nm",
        track_id="none",
        source_id="ode",
    )
    env = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync")
    with DatasetWriter(tmp_path / "d", meta) as w:
        collect(
            env, lambda o, r: r.uniform(-2, 2, (2, 1)).astype(np.float32), w, num_episodes=2, seed=0
        )
    return Dataset.open(tmp_path / "d")


def test_pretrain_runs_the_requested_updates_and_is_deterministic(tmp_path):
    sampler = TransitionSampler([_dataset(tmp_path)], n_step=TINY.n_step, gamma=TINY.gamma)
    states = []
    for _ in range(2):
        s0 = agent.init(jax.random.PRNGKey(0), TINY, 3, 1)
        states.append(
            pretrain_offline(
                s0, sampler.sample, 10, TINY, np.random.default_rng(1), updates_per_call=4
            )
        )
    assert int(states[0].update_step) == 10  # 4 + 4 + 2
    for a, b in zip(
        jax.tree_util.tree_leaves(states[0]), jax.tree_util.tree_leaves(states[1]), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_pretrain_refuses_a_dataset_of_another_layout(tmp_path):
    sampler = TransitionSampler([_dataset(tmp_path)], n_step=3, gamma=0.99)
    s0 = agent.init(jax.random.PRNGKey(0), TINY, 125, 3)
    with pytest.raises(ValueError, match="obs.*shape"):
        pretrain_offline(s0, sampler.sample, 4, TINY, np.random.default_rng(0))
