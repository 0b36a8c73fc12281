"""pia.iql: losses on hand cases, the update's order and targets, scan == loop, determinism,
checkpoint round trip, input checks. One tiny config, so each jitted entry compiles once."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.iql import agent, losses, nets
from pia.iql.config import IQLConfig, preset

CFG = preset("tiny")
OBS_DIM, ACT_DIM = 4, 2


def _batch(rng, B=CFG.batch_size, lead=()):
    term = rng.random((*lead, B)) < 0.2
    return {
        "obs": rng.normal(size=(*lead, B, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (*lead, B, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(*lead, B)).astype(np.float32),
        "next_obs": rng.normal(size=(*lead, B, OBS_DIM)).astype(np.float32),
        "discount": np.where(term, 0.0, CFG.gamma).astype(np.float32),
    }


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def _max_diff(a, b) -> float:
    return max(
        float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    )


def test_expectile_loss_hand_case():
    diff = jnp.array([2.0, -2.0, 0.0, 0.5])
    # tau 0.6: positive residuals weigh 0.6, negative (and zero) 0.4
    np.testing.assert_allclose(losses.expectile_loss(diff, 0.6), [2.4, 1.6, 0.0, 0.15], rtol=1e-6)
    # tau 0.5 is half the squared error
    np.testing.assert_allclose(losses.expectile_loss(diff, 0.5), 0.5 * diff**2, rtol=1e-6)


def test_awr_weights_hand_case_and_cap():
    q = jnp.array([1.0, 0.0, 10.0])
    v = jnp.array([0.0, 1.0, 0.0])
    w = losses.awr_weights(q, v, 1.0, 100.0)
    np.testing.assert_allclose(w, [math.e, math.exp(-1.0), 100.0], rtol=1e-6)
    w3 = losses.awr_weights(q, v, 0.5, 100.0)
    np.testing.assert_allclose(w3[:2], [math.exp(0.5), math.exp(-0.5)], rtol=1e-6)
    # no gradient flows through the weights
    g = jax.grad(lambda q_: jnp.sum(losses.awr_weights(q_, v, 1.0, 100.0)))(q)
    np.testing.assert_array_equal(g, 0.0)


def test_q_target_and_gaussian_log_prob_hand_cases():
    y = losses.q_target(jnp.array([1.0, 2.0]), jnp.array([0.99, 0.0]), jnp.array([10.0, 10.0]))
    np.testing.assert_allclose(y, [1.0 + 9.9, 2.0], rtol=1e-6)
    a, mu, log_std = (
        jnp.array([[0.5, -0.5]]),
        jnp.array([[0.0, 0.0]]),
        jnp.log(jnp.array([1.0, 2.0])),
    )
    want = (-0.5 * 0.25 - 0.0) + (-0.5 * 0.0625 - math.log(2.0)) - math.log(2 * math.pi)
    np.testing.assert_allclose(losses.gaussian_log_prob(a, mu, log_std), [want], rtol=1e-6)


def test_shapes_init_and_param_count():
    s = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    assert agent.dims(s) == (OBS_DIM, ACT_DIM)
    obs, a = jnp.ones((5, OBS_DIM)), jnp.zeros((5, ACT_DIM))
    assert nets.critic(s.critic, obs, a).shape == (2, 5)
    assert nets.value(s.value, obs).shape == (5,)
    mean, log_std = nets.actor(s.actor, obs, CFG.log_std_min, CFG.log_std_max)
    assert mean.shape == (5, ACT_DIM) and log_std.shape == (ACT_DIM,)
    np.testing.assert_array_equal(log_std, 0.0)  # official init
    assert _leaves_equal(s.critic, s.target_critic)
    # the two critics are independent draws
    assert not np.allclose(s.critic[0]["w"][0], s.critic[0]["w"][1])
    # Table 16 networks: 3 x 256 ReLU; obs 125, A 3 (racing)
    paper = jax.eval_shape(lambda k: agent.init(k, preset("paper"), 125, 3), jax.random.PRNGKey(0))
    n_v = (125 * 256 + 256) + 2 * (256 * 256 + 256) + 257
    assert nets.num_params(paper.value) == n_v
    assert nets.num_params(paper.critic) == 2 * (n_v + 3 * 256)


def test_update_follows_the_official_order():
    """Recompute one update by hand: V on the target critic, actor on the new V, critic on
    y = r + discount V_new(s'), then Polyak."""
    rng = np.random.default_rng(0)
    s = agent.init(jax.random.PRNGKey(1), CFG, OBS_DIM, ACT_DIM)
    # make target != online so that using the wrong one is visible
    s = s._replace(target_critic=jax.tree_util.tree_map(lambda x: 1.1 * x, s.target_critic))
    b = agent.check_batch(_batch(rng), CFG, OBS_DIM, ACT_DIM)
    new, m = agent.update(s, CFG, b)
    q_t = jnp.min(nets.critic(s.target_critic, b["obs"], b["action"]), axis=0)
    v_old = nets.value(s.value, b["obs"])
    want_v_loss = jnp.mean(losses.expectile_loss(q_t - v_old, CFG.expectile))
    np.testing.assert_allclose(m["iql/value_loss"], want_v_loss, rtol=1e-5)
    v_new = nets.value(new.value, b["obs"])
    w = jnp.minimum(jnp.exp(CFG.temperature * (q_t - v_new)), CFG.max_weight)
    mean, log_std = nets.actor(s.actor, b["obs"], CFG.log_std_min, CFG.log_std_max)
    want_pi = -jnp.mean(w * losses.gaussian_log_prob(b["action"], mean, log_std))
    np.testing.assert_allclose(m["iql/actor_loss"], want_pi, rtol=1e-5)
    y = b["reward"] + b["discount"] * nets.value(new.value, b["next_obs"])
    np.testing.assert_allclose(m["iql/target_mean"], jnp.mean(y), rtol=1e-5, atol=1e-6)
    q = nets.critic(s.critic, b["obs"], b["action"])
    np.testing.assert_allclose(m["iql/critic_loss"], jnp.mean(jnp.sum((q - y) ** 2, 0)), rtol=1e-5)
    want_target = jax.tree_util.tree_map(
        lambda o, t: CFG.tau * o + (1 - CFG.tau) * t, new.critic, s.target_critic
    )
    assert _max_diff(new.target_critic, want_target) < 1e-6
    assert int(new.step) == 1


def test_scan_equals_loop_and_determinism():
    rng = np.random.default_rng(3)
    stack = _batch(rng, lead=(4,))
    s0 = agent.init(jax.random.PRNGKey(2), CFG, OBS_DIM, ACT_DIM)
    looped = s0
    for k in range(4):
        looped, _ = agent.update(looped, CFG, {n: v[k] for n, v in stack.items()})
    scanned, metrics = agent.update_many(s0, CFG, stack)
    # float32: scan and loop compile to different XLA programs; 1e-5 absolute on weights
    # after 4 Adam steps of lr 3e-4 is far below one step's change (~3e-4)
    assert _max_diff(looped, scanned) < 1e-5
    assert int(scanned.step) == 4 and set(metrics) >= {"iql/value_loss", "iql/actor_loss"}
    again, _ = agent.update_many(
        agent.init(jax.random.PRNGKey(2), CFG, OBS_DIM, ACT_DIM), CFG, stack
    )
    assert _leaves_equal(scanned, again), "same seed and data must give identical params"
    other = agent.init(jax.random.PRNGKey(3), CFG, OBS_DIM, ACT_DIM)
    assert not _leaves_equal(s0.critic, other.critic)


def test_compiles_once_per_config():
    rng = np.random.default_rng(4)
    s = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    s, _ = agent.update(s, CFG, _batch(rng))
    before = agent.TRACES["update"]
    for _ in range(3):
        s, _ = agent.update(s, CFG, _batch(rng))
    assert agent.TRACES["update"] == before


def test_cosine_actor_lr_and_constant():
    """The actor's lr decays to 0 over num_updates: the last update of a cosine run leaves the
    actor unchanged (lr(T) = 0), a constant schedule does not."""
    rng = np.random.default_rng(5)
    b = _batch(rng)
    for schedule, frozen in (("cosine", True), ("constant", False)):
        cfg = CFG.replace(actor_lr_schedule=schedule, num_updates=2)
        s = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
        s, _ = agent.update(s, cfg, b)
        s, _ = agent.update(s, cfg, b)
        s2, _ = agent.update(s, cfg, b)  # optax count 2 = T: lr 0 under cosine
        assert _leaves_equal(s.actor, s2.actor) == frozen, schedule


def test_act_deterministic_is_the_mean_and_samples_are_clipped():
    s = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    obs = np.random.default_rng(0).normal(size=(6, OBS_DIM)).astype(np.float32)
    s, a = agent.act(s, CFG, obs, deterministic=True)
    mean, _ = nets.actor(s.actor, obs, CFG.log_std_min, CFG.log_std_max)
    np.testing.assert_allclose(a, mean, atol=1e-7)
    wide = s._replace(actor={**s.actor, "log_std": jnp.full((ACT_DIM,), 2.0)})
    _, b = agent.act(wide, CFG, np.repeat(obs, 50, axis=0), deterministic=False)
    assert np.all(np.abs(b) <= 1.0) and np.any(np.abs(b) == 1.0)
    k0 = s.key
    s, _ = agent.act(s, CFG, obs, deterministic=False)
    assert not np.array_equal(k0, s.key), "act must advance the key"


def test_save_load_round_trip_and_resume(tmp_path):
    rng = np.random.default_rng(6)
    s = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    s, _ = agent.update(s, CFG, _batch(rng))
    agent.save(tmp_path / "iql", s, CFG, {"note": "x"})
    loaded, cfg = agent.load(tmp_path / "iql")
    assert cfg == CFG and isinstance(loaded, agent.IQLState)
    assert _leaves_equal(s, loaded)
    b = _batch(rng)
    a, _ = agent.update(s, CFG, b)
    c, _ = agent.update(loaded, CFG, b)
    assert _leaves_equal(a, c), "resume must be bit-identical"
    (tmp_path / "iql.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="format"):
        agent.load(tmp_path / "iql")


def test_bad_batches_fail_clearly():
    rng = np.random.default_rng(7)
    s = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    b = _batch(rng)
    with pytest.raises(ValueError, match="missing"):
        agent.update(s, CFG, {k: v for k, v in b.items() if k != "discount"})
    with pytest.raises(ValueError, match="shape"):
        agent.update(s, CFG, {**b, "action": b["action"][:, :1]})
    bad = b["reward"].copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        agent.update(s, CFG, {**b, "reward": bad})
    with pytest.raises(ValueError, match="n_step=1"):
        agent.update(s, CFG, {**b, "discount": np.full_like(b["discount"], CFG.gamma**3)})
    clipped = agent.check_batch({**b, "action": np.full_like(b["action"], 1.0)}, CFG, 4, 2)
    assert np.all(clipped["action"] == np.float32(1.0 - CFG.action_clip_eps))
    with pytest.raises(ValueError, match="obs"):
        agent.act(s, CFG, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="expectile"):
        IQLConfig(expectile=1.0)
    with pytest.raises(ValueError, match="unknown"):
        IQLConfig.from_dict({"nope": 1})
    assert IQLConfig.from_dict(CFG.to_dict()) == CFG
