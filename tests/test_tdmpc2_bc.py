"""The behaviour-cloning term of the policy prior (TDMPC2Config.bc_coef, TD3+BC's regulariser):
its loss is the rho-weighted action MSE, it is absent at 0 (the published update), and with a
large weight the prior's deterministic action moves to the data's action where Q gives it no
preference."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.tdmpc2 import agent, losses
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import preset

CFG = preset("tiny", num_tracks=1, batch_size=32)
OBS_DIM, ACT_DIM = 4, 2
TARGET_ACTION = np.array([0.6, -0.4], np.float32)
"""Every data action: a behaviour the prior should copy."""


def _batch(rng: np.random.Generator, cfg) -> dict:
    """Random observations, constant data actions and zero rewards: Q learns no action
    preference, so only the BC term shapes the prior."""
    B, H = cfg.batch_size, cfg.horizon
    return {
        "obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "action": np.broadcast_to(TARGET_ACTION, (B, H, ACT_DIM)).astype(np.float32),
        "reward": np.zeros((B, H), np.float32),
        "terminated": np.zeros((B, H), np.float32),
        "track_id": np.zeros(B, np.int32),
        "source_id": np.zeros(B, np.int32),
    }


def test_bc_loss_is_the_rho_weighted_action_mse():
    mean = jnp.zeros((3, 2, 2))
    data = jnp.stack([jnp.full((2, 2), v) for v in (1.0, 2.0, 0.0)])  # per-t MSE 1, 4, 0
    rho = 0.5
    expected = (1.0 * 1 + 0.5 * 4 + 0.25 * 0) / 3
    assert float(losses.bc_loss(mean, data, rho)) == pytest.approx(expected)


def test_bc_coef_is_validated():
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="bc_coef"):
            CFG.replace(bc_coef=bad)


def _prior_action(state, cfg, obs):
    task = wm.task_vector(cfg, jnp.zeros(len(obs), jnp.int32), jnp.zeros(len(obs), jnp.int32))
    z = wm.encode(state.params, cfg, jnp.asarray(obs), task)
    a, _ = wm.pi(state.params, cfg, z, task, None)
    return np.asarray(a)


def test_bc_pulls_the_prior_to_the_data_action_and_is_off_at_zero():
    rng = np.random.default_rng(0)
    test_obs = rng.normal(size=(64, OBS_DIM)).astype(np.float32)
    errors, bc_metric = {}, {}
    for coef in (0.0, 2.0):
        cfg = CFG.replace(bc_coef=coef)
        state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
        batches = np.random.default_rng(1)
        for _ in range(300):
            state, info = agent.update(state, cfg, _batch(batches, cfg))
        errors[coef] = float(np.abs(_prior_action(state, cfg, test_obs) - TARGET_ACTION).mean())
        bc_metric[coef] = float(info["train/pi_bc_loss"])
    assert bc_metric[0.0] == 0.0  # not computed: the published update
    assert errors[2.0] < 0.1, errors
    assert errors[0.0] > 3 * errors[2.0], errors
