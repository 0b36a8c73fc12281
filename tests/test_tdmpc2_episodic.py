"""Issue 14's TD-MPC2 changes: the entropy form, the termination head ([T] episodic mode) in
the update and the planner, and the probe diagnostics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.tdmpc2 import agent, planner, probe
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import preset

OBS_DIM, ACT_DIM = 6, 3
CFG = preset("tiny", episodic=True, uncertainty="none")


def test_termination_head_only_in_episodic_mode():
    key = jax.random.PRNGKey(0)
    with_head = wm.init(key, CFG, OBS_DIM, ACT_DIM)
    without = wm.init(key, CFG.replace(episodic=False), OBS_DIM, ACT_DIM)
    assert "termination" in with_head and "termination" not in without
    # the other components do not depend on whether the head exists
    for name in without:
        for a, b in zip(
            jax.tree_util.tree_leaves(with_head[name]),
            jax.tree_util.tree_leaves(without[name]),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)


def test_squashed_entropy_penalises_saturation_gaussian_does_not():
    """At a fixed std, pushing the mean into tanh's flat tails lowers the squashed entropy
    (the tanh correction), while current [T]'s Gaussian form does not see the mean at all:
    the reason its prior saturates (reference/tdmpc2.md)."""
    eps = jax.random.normal(jax.random.PRNGKey(0), (4096, ACT_DIM))
    log_std = jnp.full((4096, ACT_DIM), -1.0)

    def entropies(mu):
        a = jnp.tanh(mu + jnp.exp(log_std) * eps)
        from pia.tdmpc2.math import gaussian_logprob, tanh_log_det

        info = wm.PolicyInfo(
            mean=jnp.full_like(eps, mu),
            log_std=log_std,
            log_prob=gaussian_logprob(eps, log_std) - tanh_log_det(a),
            scaled_entropy=-ACT_DIM * gaussian_logprob(eps, log_std),
        )
        return float(info.entropy("squashed").mean()), float(info.entropy("gaussian").mean())

    sq0, g0 = entropies(0.0)
    sq3, g3 = entropies(3.0)
    assert sq3 < sq0 - 3.0, (sq0, sq3)
    assert g3 == pytest.approx(g0)


def _episodic_batch(rng, B):
    """Sequences of a deterministic system, obs_{t+1} = obs_t + 0.5 [a_t, 0...]: the last step
    terminates exactly when obs_H[0] > 0, so the flag is predictable from a latent rollout."""
    H = CFG.horizon
    action = rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32)
    obs = np.repeat(rng.normal(size=(B, 1, OBS_DIM)), H + 1, axis=1).astype(np.float32)
    obs[:, 1:, :ACT_DIM] += 0.5 * np.cumsum(action, axis=1)
    term = np.zeros((B, H), np.float32)
    term[:, -1] = obs[:, -1, 0] > 0
    return {
        "obs": obs,
        "action": action,
        "reward": np.ones((B, H), np.float32),
        "terminated": term,
        "track_id": np.zeros(B, np.int32),
        "source_id": np.zeros(B, np.int32),
    }


def test_termination_head_learns_the_flag():
    """From BCE at logit 0 (log 2) to far below the base rate's entropy H(1/6) = 0.45 nat (a
    head that ignored its input could reach no lower), then classify held-out sequences from
    their latent rollouts."""
    cfg = CFG.replace(batch_size=64)
    state = agent.init(jax.random.PRNGKey(1), cfg, OBS_DIM, ACT_DIM)
    rng = np.random.default_rng(0)
    losses = []
    for _ in range(800):
        state, info = agent.update(state, cfg, _episodic_batch(rng, cfg.batch_size))
        losses.append(float(info["train/termination_loss"]))
    assert losses[0] == pytest.approx(np.log(2.0), abs=0.05)
    assert np.mean(losses[-20:]) < 0.2, losses[-20:]
    test = _episodic_batch(np.random.default_rng(9), 256)
    task = wm.task_vector(cfg, test["track_id"], test["source_id"])
    z = wm.encode(state.params, cfg, test["obs"][:, 0], task)
    for t in range(cfg.horizon):  # the latent rollout the planner sees
        z = wm.next(state.params, cfg, z, test["action"][:, t], task)
    p = np.asarray(jax.nn.sigmoid(wm.termination_logit(state.params, cfg, z, task)))
    truth = test["terminated"][:, -1] > 0
    assert ((p > 0.5) == truth).mean() > 0.8


@pytest.mark.parametrize("detach", [False, True])
def test_detached_termination_head_trains_no_latent(detach):
    """`termination_detach`: with every other world-model loss weighted 0, one update moves
    the head either way, and the encoder and dynamics only when the BCE reaches them (Adam
    without weight decay leaves a parameter with zero gradient where it is)."""
    cfg = CFG.replace(batch_size=32, consistency_coef=0.0, reward_coef=0.0, value_coef=0.0,
                      termination_detach=detach)  # fmt: skip
    state = agent.init(jax.random.PRNGKey(1), cfg, OBS_DIM, ACT_DIM)
    before = jax.tree_util.tree_map(np.array, state.params)
    state, _ = agent.update(state, cfg, _episodic_batch(np.random.default_rng(0), 32))

    def moved(name):
        pairs = zip(jax.tree_util.tree_leaves(before[name]),
                    jax.tree_util.tree_leaves(state.params[name]), strict=True)  # fmt: skip
        return any(not np.array_equal(a, np.asarray(b)) for a, b in pairs)

    assert moved("termination")
    assert moved("encoder") is not detach and moved("dynamics") is not detach


def _with_termination_bias(params, bias):
    params = jax.tree_util.tree_map(jnp.copy, params)
    params["termination"][-1]["w"] = jnp.zeros_like(params["termination"][-1]["w"])
    params["termination"][-1]["b"] = jnp.full_like(params["termination"][-1]["b"], bias)
    return params


@pytest.mark.parametrize(
    "form",
    [
        pytest.param("none", marks=pytest.mark.slow),
        "tdmpc2",
        pytest.param("fowm", marks=pytest.mark.slow),
    ],
)
def test_planner_masks_everything_after_a_predicted_termination(form):
    cfg = CFG.replace(uncertainty=form, uncertainty_coef=0.3)
    params = wm.init(jax.random.PRNGKey(2), cfg, OBS_DIM, ACT_DIM)
    k_r, k_q = jax.random.split(jax.random.PRNGKey(3))
    params["reward"][-1]["w"] = 0.5 * jax.random.normal(k_r, params["reward"][-1]["w"].shape)
    params["q"][-1]["w"] = 0.5 * jax.random.normal(k_q, params["q"][-1]["w"].shape)
    rng = np.random.default_rng(0)
    N = 16
    task = wm.task_vector(cfg, jnp.zeros(N, jnp.int32), jnp.zeros(N, jnp.int32))
    z = wm.encode(params, cfg, jnp.asarray(rng.normal(size=(N, OBS_DIM)), jnp.float32), task)
    actions = jnp.asarray(rng.uniform(-1, 1, (cfg.horizon, N, ACT_DIM)), jnp.float32)
    key = jax.random.PRNGKey(4)
    dead = planner.estimate_value(_with_termination_bias(params, 30.0), cfg, z, actions, task, key)
    r0 = wm.Q_values(wm.reward(params, cfg, z, actions[0], task), cfg)
    pen0 = 0.0
    if form == "fowm":  # the penalty of (z_0, a_0) belongs to a live latent
        q0 = wm.Q_values(wm.Q(params["q"], cfg, z, actions[0], task), cfg)
        pen0 = cfg.uncertainty_coef * jnp.std(q0, axis=0, ddof=1)
    # float32: the scan and the direct call round the two-hot decode differently (1e-6 abs)
    np.testing.assert_allclose(dead, r0 - pen0, rtol=1e-5, atol=1e-5)
    # never terminating: exactly the non-episodic value
    alive = planner.estimate_value(
        _with_termination_bias(params, -30.0), cfg, z, actions, task, key
    )
    plain = planner.estimate_value(params, cfg.replace(episodic=False), z, actions, task, key)
    np.testing.assert_allclose(alive, plain, rtol=1e-6, atol=1e-6)


def test_update_logs_prior_diagnostics():
    state = agent.init(jax.random.PRNGKey(5), CFG, OBS_DIM, ACT_DIM)
    state, info = agent.update(state, CFG, _episodic_batch(np.random.default_rng(1), 8))
    for k in ("train/pi_saturation", "train/pi_entropy", "train/pi_log_std"):
        assert np.isfinite(float(info[k])), k
    assert 0.0 <= float(info["train/pi_saturation"]) <= 1.0


def test_probe_metrics_match_a_direct_evaluation():
    params = wm.init(jax.random.PRNGKey(6), CFG, OBS_DIM, ACT_DIM)
    w = params["q"][-1]["w"]
    params["q"][-1]["w"] = 0.5 * jax.random.normal(jax.random.PRNGKey(7), w.shape)
    obs = np.random.default_rng(2).normal(size=(5, OBS_DIM)).astype(np.float32)
    ids = np.zeros(5, np.int32)
    m = probe.probe_metrics(params, CFG, "rest", obs, ids, ids)
    task = wm.task_vector(CFG, ids, ids)
    z = wm.encode(params, CFG, obs, task)
    q = []
    for a in probe.probe_actions():
        a_b = jnp.broadcast_to(jnp.asarray(a), (5, ACT_DIM))
        q.append(np.asarray(wm.Q_values(wm.Q(params["q"], CFG, z, a_b, task), CFG)).mean(0))
    q = np.stack(q, axis=1)  # (S, 4): right, straight, left, stop
    assert m["probe/rest_q_straight"] == pytest.approx(q[:, 1].mean(), rel=1e-5, abs=1e-6)
    assert m["probe/rest_q_stop"] == pytest.approx(q[:, 3].mean(), rel=1e-5, abs=1e-6)
    # differences of decoded Qs: float32 rounding of each Q scales with |Q| (~10 here; the
    # jitted probe and these eager calls differed by 1.9e-5 on an AMD EPYC, 2026-12-22)
    tol = 1e-5 * (1.0 + float(np.abs(q).max()))
    steer = q[:, :3]
    assert m["probe/rest_q_spread"] == pytest.approx((steer.max(1) - steer.min(1)).mean(), abs=tol)
    margin = (q[:, 1] - np.maximum(q[:, 0], q[:, 2])).mean()
    assert m["probe/rest_straight_margin"] == pytest.approx(margin, abs=tol)
    go = (q[:, 1] - q[:, 3]).mean()
    assert m["probe/rest_go_margin"] == pytest.approx(go, abs=tol) and abs(go) > tol
    assert 0.0 <= m["probe/rest_prior_steer_abs"] <= 1.0


def test_dynamics_probe_is_one_minus_the_error_ratio_to_standing_still():
    params = wm.init(jax.random.PRNGKey(8), CFG, OBS_DIM, ACT_DIM)
    rng = np.random.default_rng(3)
    obs, nxt = (rng.normal(size=(6, OBS_DIM)).astype(np.float32) for _ in range(2))
    act = rng.uniform(-1, 1, (6, ACT_DIM)).astype(np.float32)
    ids = np.zeros(6, np.int32)
    m = probe.dynamics_metrics(params, CFG, "data", obs, act, nxt, ids, ids)
    task = wm.task_vector(CFG, ids, ids)
    z, zn = wm.encode(params, CFG, obs, task), wm.encode(params, CFG, nxt, task)
    model = float(np.mean((np.asarray(wm.next(params, CFG, z, act, task)) - np.asarray(zn)) ** 2))
    still = float(np.mean((np.asarray(z) - np.asarray(zn)) ** 2))
    assert m["probe/data_dyn_mse"] == pytest.approx(model, rel=1e-5)
    assert m["probe/data_dyn_r2"] == pytest.approx(1 - model / still, rel=1e-4, abs=1e-6)
    same = probe.dynamics_metrics(params, CFG, "data", obs, act, obs, ids, ids)  # o' = o
    assert same["probe/data_dyn_r2"] < 0  # any model error is worse than 'nothing moves'
