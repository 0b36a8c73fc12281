"""Acting near or with the policy prior: MPPI started from the prior's trajectory
(TDMPC2Config.prior_mean) and finetuning episodes driven by the prior alone
(FinetuneConfig.actor = 'prior', official TD-MPC2's mpc=false)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from pia.tdmpc2 import agent
from pia.tdmpc2.config import preset

OBS_DIM, ACT_DIM = 4, 2
PRIOR_ACTION = np.array([0.6, -0.4], np.float32)


def _state_with_constant_prior(cfg):
    """A fresh agent whose prior's mean action is PRIOR_ACTION in every state: the mean half
    of the policy head's last layer is zeroed and its bias set to atanh(PRIOR_ACTION)."""
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    head = dict(state.params["pi"][-1])
    head["w"] = head["w"].at[:, :ACT_DIM].set(0.0)
    head["b"] = head["b"].at[:ACT_DIM].set(np.arctanh(PRIOR_ACTION))
    params = {**state.params, "pi": [*state.params["pi"][:-1], head]}
    return state._replace(params=params)


def _plan(cfg, state, obs):
    E = len(obs)
    _, out = agent.act(
        state, cfg, obs, [0] * E, [0] * E, agent.initial_mean(cfg, E, ACT_DIM),
        np.ones(E, bool), explore=False,
    )  # fmt: skip
    return np.asarray(out.mean), np.asarray(out.action)


@pytest.mark.parametrize("prior_mean", [False, True])
def test_prior_mean_starts_mppi_from_the_prior_trajectory(prior_mean):
    # a narrow search (std 0.05) and no sampled prior trajectories: the plan stays where
    # it started, at the prior's trajectory with prior_mean, at the zero warm start without
    cfg = preset("tiny", num_tracks=1).replace(
        prior_mean=prior_mean, max_std=0.05, min_std=0.05, num_pi_trajs=0
    )
    state = _state_with_constant_prior(cfg)
    obs = np.random.default_rng(0).normal(size=(3, OBS_DIM)).astype(np.float32)
    mean, action = _plan(cfg, state, obs)
    start = PRIOR_ACTION if prior_mean else np.zeros(ACT_DIM, np.float32)
    assert mean.shape == (3, cfg.horizon, ACT_DIM)
    np.testing.assert_allclose(mean, np.broadcast_to(start, mean.shape), atol=0.1)
    np.testing.assert_allclose(action, np.broadcast_to(start, action.shape), atol=0.2)


def test_prior_mean_is_off_by_default_and_max_std_is_checked():
    cfg = preset("tiny", num_tracks=1)
    assert cfg.prior_mean is False and cfg.max_std == 2.0
    with pytest.raises(ValueError, match="max_std"):
        cfg.replace(max_std=0.01)  # below min_std


class _ScriptedEnv:
    """A 3-step stand-in for RacingEnv that records the actions it is given."""

    def __init__(self):
        self.actions = []
        self.core = None

    def reset(self, seed=None):
        self.t = 0
        return np.full(OBS_DIM, 0.5, np.float32), {}

    def step(self, action):
        self.actions.append(np.asarray(action))
        self.t += 1
        obs = np.full(OBS_DIM, 0.5 - 0.1 * self.t, np.float32)
        return obs, 1.0, False, self.t >= 3, {"reason": "time_limit"}


def test_finetune_actor_prior_drives_with_the_policy_prior(monkeypatch):
    from pia.pipeline import finetune

    monkeypatch.setattr(finetune, "episode_summary", lambda env, info, te, tr: dict(info))
    cfg = preset("tiny", num_tracks=1)
    state = _state_with_constant_prior(cfg)
    env = _ScriptedEnv()
    _, trans, summary = finetune.run_episode(
        env, state, cfg, 0, 0, seed=0, explore=False, agent=agent, actor="prior"
    )
    obs, actions = trans[0], trans[1]
    assert obs.shape == (4, OBS_DIM) and actions.shape == (3, ACT_DIM)
    _, expected = agent.act_policy(state, cfg, obs[:-1], [0] * 3, [0] * 3, explore=False)
    np.testing.assert_allclose(actions, np.asarray(expected), atol=1e-6)
    np.testing.assert_allclose(actions, np.broadcast_to(PRIOR_ACTION, (3, ACT_DIM)), atol=1e-5)
    assert summary["reason"] == "time_limit"
    with pytest.raises(ValueError, match="actor"):
        finetune.run_episode(env, state, cfg, 0, 0, seed=0, explore=False, agent=agent,
                             actor="mppi")  # fmt: skip


def test_actor_and_planner_flags_reach_the_configs():
    from pia.pipeline import flags
    from pia.pipeline.config import RunConfig

    cfg = flags.apply(
        RunConfig(),
        {"finetune.actor": "prior", "agent.prior_mean": True, "agent.max_std": 0.3},
    )
    assert cfg.finetune.actor == "prior"
    tcfg = cfg.agent.tdmpc2(num_tracks=1, num_sources=2)
    assert tcfg.prior_mean is True and tcfg.max_std == 0.3
    with pytest.raises(ValueError, match="actor"):
        flags.apply(RunConfig(), {"finetune.actor": "mppi"})
