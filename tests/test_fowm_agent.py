"""pia.fowm: losses on hand cases, the update's targets, the target-update schedule, the
planner (warm start, penalty, explicit noise), scan == loop, determinism, checkpoint round
trip, task conditioning and input checks. One tiny config so each entry compiles once."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.fowm import agent, losses, model, planner
from pia.fowm.config import FOWMConfig, preset

CFG = preset("tiny")
OBS_DIM, ACT_DIM, E = 6, 2, 3
H = CFG.horizon


def _batch(rng, B=CFG.batch_size, lead=()):
    term = np.zeros((*lead, B, H), np.float32)
    term[..., -1] = rng.random((*lead, B)) < 0.3
    return {
        "obs": rng.normal(size=(*lead, B, H + 1, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (*lead, B, H, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(*lead, B, H)).astype(np.float32),
        "terminated": term,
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


def fresh(seed=0, cfg=CFG):
    return agent.init(jax.random.PRNGKey(seed), cfg, OBS_DIM, ACT_DIM)


# --- losses ---------------------------------------------------------------------------------
def test_sequence_losses_hand_cases():
    rho = 0.5
    # consistency: mean over L then rho^t sum over t
    z_pred = jnp.array([[[1.0, 0.0]], [[0.0, 0.0]]])  # (H=2, B=1, L=2)
    z_tgt = jnp.zeros_like(z_pred).at[1, 0, 1].set(2.0)
    np.testing.assert_allclose(losses.consistency_loss(z_pred, z_tgt, rho), [0.5 + 0.5 * 2.0])
    r_pred, r = jnp.array([[1.0], [3.0]]), jnp.array([[0.0], [1.0]])
    np.testing.assert_allclose(losses.reward_loss(r_pred, r, rho), [1.0 + 0.5 * 4.0])
    q = jnp.array([[[1.0], [0.0]], [[-1.0], [2.0]]])  # (K=2, H=2, B=1)
    y = jnp.array([[0.0], [1.0]])
    np.testing.assert_allclose(losses.q_loss(q, y, rho), [(1 + 1) + 0.5 * (1 + 1)])
    v, vt = jnp.array([[0.0], [0.0]]), jnp.array([[1.0], [-1.0]])
    np.testing.assert_allclose(losses.v_loss(v, vt, 0.6, rho), [0.6 + 0.5 * 0.4], rtol=1e-6)
    td = losses.td_target(
        jnp.array([[1.0, 1.0]]), jnp.array([[0.0, 1.0]]), jnp.array([[2.0, 2.0]]), 0.9
    )
    np.testing.assert_allclose(td, [[1.0 + 1.8, 1.0]], rtol=1e-6)


def test_policy_loss_hand_case():
    pi_a = jnp.zeros((2, 1, 1))  # (H, B, A)
    a = jnp.array([[[1.0]], [[0.0]]])
    w = jnp.array([[2.0], [1.0]])
    c = 0.5 * math.log(2 * math.pi)
    lp = jnp.array([-0.5 - c, -c])  # per t
    want = -jnp.mean(jnp.array([1.0, 0.5]) * jnp.array([2.0, 1.0]) * lp)
    np.testing.assert_allclose(losses.policy_loss(pi_a, a, w, 0.5), want, rtol=1e-6)


def test_pi_sample_truncates_noise_and_bounds():
    mean = jnp.array([0.0, 0.0, 0.99, -0.5])
    eps = jnp.array([100.0, -0.5, 10.0, 2.0])
    out = model.pi_sample(mean, eps, 0.05, 0.3)
    np.testing.assert_allclose(out, [0.3, -0.025, 1 - 1e-6, -0.4], rtol=1e-6)


# --- model ----------------------------------------------------------------------------------
@pytest.mark.slow  # paper-size compile; CI time
def test_shapes_zero_heads_and_paper_size():
    s = fresh()
    p, task = s.params, jnp.zeros((5, 0))
    z = model.encode(p, jnp.ones((5, OBS_DIM)), task)
    a = jnp.zeros((5, ACT_DIM))
    assert z.shape == (5, CFG.latent_dim) and bool(jnp.all((z > 0) & (z < 1)))
    assert model.next(p, z, a, task).shape == z.shape
    assert model.Q(p["q"], z, a, task).shape == (CFG.num_q, 5)
    assert model.V(p, z, task).shape == (5,) and model.pi(p, z, task).shape == (5, ACT_DIM)
    np.testing.assert_array_equal(model.reward(p, z, a, task), 0.0)  # [F] zero-init heads
    np.testing.assert_array_equal(model.Q(p["q"], z, a, task), 0.0)
    assert _leaves_equal(s.target, {"encoder": p["encoder"], "q": p["q"]})
    shapes = jax.eval_shape(lambda k: model.init(k, preset("paper"), 125, 3), jax.random.PRNGKey(0))
    q_one = (53 * 512 + 512 + 2 * 512) + (512 * 512 + 512) + 513
    assert model.num_params(shapes["q"]) == 5 * q_one
    assert shapes["encoder"][1]["w"].shape == (256, 50)


def test_pick_two_is_distinct():
    pairs = jax.vmap(lambda k: model.pick_two(k, 5))(jax.random.split(jax.random.PRNGKey(0), 500))
    assert bool(jnp.all(pairs[:, 0] != pairs[:, 1])) and set(np.unique(pairs)) == set(range(5))


@pytest.mark.slow  # another compile; CI time
def test_task_conditioning_changes_every_component():
    cfg = CFG.replace(task_conditioning="all", num_tracks=3)
    p = model.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    p["reward"][-1]["w"] = jnp.ones_like(p["reward"][-1]["w"])
    p["q"][-1]["w"] = jnp.ones_like(p["q"][-1]["w"])
    obs, a = jnp.ones((2, OBS_DIM)), jnp.zeros((2, ACT_DIM))
    t = model.task_vector(cfg, jnp.array([0, 2]), jnp.array([0, 1]))
    assert t.shape == (2, 5)
    z = model.encode(p, obs, t)
    assert not np.allclose(z[0], z[1])
    zz = jnp.broadcast_to(z[:1], z.shape)  # same latent, different task
    for out in (
        model.next(p, zz, a, t),
        model.reward(p, zz, a, t),
        model.pi(p, zz, t),
        model.V(p, zz, t),
        model.Q(p["q"], zz, a, t)[0],
    ):
        assert not np.allclose(out[0], out[1])


# --- update ---------------------------------------------------------------------------------
@pytest.mark.slow  # another compile; CI time
def test_update_targets_and_polyak_schedule():
    rng = np.random.default_rng(0)
    s = fresh(1)
    s = s._replace(target=jax.tree_util.tree_map(lambda x: 1.1 * x, s.target))
    b = agent.check_batch(_batch(rng), CFG, OBS_DIM, ACT_DIM)
    s1, m = agent.update(s, CFG, b)

    @jax.jit
    def by_hand(s, b):  # TD target (online encoder and V), consistency loss
        obs = jnp.swapaxes(b["obs"], 0, 1)
        task = jnp.zeros((CFG.batch_size, 0))
        next_v = model.V(s.params, model.encode(s.params, obs[1:], task), task)
        done = jnp.swapaxes(b["terminated"], 0, 1)
        td = jnp.swapaxes(b["reward"], 0, 1) + CFG.discount * (1 - done) * next_v
        acts = jnp.swapaxes(b["action"], 0, 1)

        def cons(encoder_params):  # mean_b sum_t rho^t mean_L (z_{t+1} - h(o_{t+1}))^2
            z, total = model.encode(s.params, obs[0], task), 0.0
            for t in range(H):
                z = model.next(s.params, z, acts[t], task)
                err = jnp.mean((z - model.encode(encoder_params, obs[t + 1], task)) ** 2, -1)
                total = total + CFG.rho**t * err
            return jnp.mean(total)

        return jnp.mean(td), cons(s.target), cons(s.params)

    td_mean, with_target, with_online = by_hand(s, b)
    np.testing.assert_allclose(m["fowm/td_target_mean"], td_mean, rtol=1e-5, atol=1e-6)
    # the consistency target is the *target* encoder (made different from the online one)
    np.testing.assert_allclose(m["fowm/consistency_loss"], with_target, rtol=1e-5)
    assert not np.isclose(float(with_target), float(with_online), rtol=1e-3)
    # step 0 -> Polyak (0 % 2 == 0); step 1 -> none; step 2 -> Polyak
    online = {"encoder": s1.params["encoder"], "q": s1.params["q"]}
    want = jax.tree_util.tree_map(lambda t, o: t + CFG.tau * (o - t), s.target, online)
    assert _max_diff(s1.target, want) < 1e-6
    s2, _ = agent.update(s1, CFG, b)
    assert _leaves_equal(s2.target, s1.target)
    s3, _ = agent.update(s2, CFG, b)
    assert not _leaves_equal(s3.target, s2.target)
    assert int(s3.step) == 3


def test_policy_learns_only_from_its_own_loss():
    """Every component moves in one update (pi through AWR, the rest through the world model)."""
    rng = np.random.default_rng(1)
    s = fresh(2)
    s1, _ = agent.update(s, CFG, _batch(rng))
    assert not _leaves_equal(s.params["pi"], s1.params["pi"])
    for name in ("encoder", "dynamics", "reward", "q", "v"):
        assert not _leaves_equal(s.params[name], s1.params[name]), name


def test_scan_equals_loop_and_determinism():
    rng = np.random.default_rng(3)
    stack = _batch(rng, lead=(3,))
    looped = fresh(4)
    for k in range(3):
        looped, _ = agent.update(looped, CFG, {n: v[k] for n, v in stack.items()})
    scanned, metrics = agent.update_many(fresh(4), CFG, stack)
    # float32 with different XLA programs (scan vs separate calls): 1e-5 absolute on every
    # weight after 3 Adam steps of lr 3e-4 (a step moves weights by ~3e-4)
    assert _max_diff(looped, scanned) < 1e-5
    assert "fowm/pi_loss" in metrics and int(scanned.step) == 3
    again, _ = agent.update_many(fresh(4), CFG, stack)
    assert _leaves_equal(scanned, again)
    assert not _leaves_equal(fresh(4).params, fresh(5).params)


@pytest.mark.slow
def test_learns_a_toy_world():
    """On a fixed batch the world-model loss falls by at least half in 150 updates."""
    rng = np.random.default_rng(8)
    b = _batch(rng, B=32)
    b["reward"] = b["action"][..., 0]  # reward = first action: learnable from (z, a)
    cfg = CFG.replace(batch_size=32, lr=3e-3)
    s = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    stack = {k: np.broadcast_to(v, (50, *v.shape)) for k, v in b.items()}
    s, first = agent.update_many(s, cfg, {k: v[:1] for k, v in stack.items()})
    for _ in range(3):
        s, last = agent.update_many(s, cfg, stack)
    assert float(last["fowm/reward_loss"]) < 0.5 * float(first["fowm/reward_loss"])


# --- planner --------------------------------------------------------------------------------
def _noise(key, cfg=CFG, n=E):
    return jax.vmap(lambda k: planner.draw_noise(k, cfg, ACT_DIM))(jax.random.split(key, n))


def test_warm_start():
    prev = jnp.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(planner.warm_start(prev, False), [[2, 3], [4, 5], [0, 0]])
    np.testing.assert_array_equal(planner.warm_start(prev, True), 0.0)


@pytest.mark.slow  # paper-size compile; CI time
def test_plan_shapes_determinism_and_explore():
    s = fresh()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(E, OBS_DIM)).astype(np.float32)
    mean0 = agent.initial_mean(CFG, E, ACT_DIM)
    task = jnp.zeros((E, 0))
    noise = _noise(jax.random.PRNGKey(1))
    args = (s.params, CFG, obs, task, mean0, jnp.ones(E, bool))
    a = planner.plan(*args, jnp.float32(0.0), noise)
    b = planner.plan(*args, jnp.float32(0.0), noise)
    c = planner.plan(*args, jnp.float32(1.0), noise)
    assert a.action.shape == (E, ACT_DIM) and a.mean.shape == (E, H, ACT_DIM)
    assert _leaves_equal(a, b)
    np.testing.assert_allclose(
        c.action, np.clip(a.action + a.std[:, 0] * noise.explore, -1, 1), atol=1e-6
    )
    assert bool(jnp.all(a.std >= CFG.min_std - 1e-7)) and bool(jnp.all(a.std <= CFG.max_std))
    s1, out = agent.act(s, CFG, obs, None, None, mean0, [True] * E, explore=False)
    assert not np.array_equal(s.key, s1.key) and out.action.shape == (E, ACT_DIM)
    before = planner.TRACES["plan"]
    agent.act(s1, CFG, obs, None, None, out.mean, [False] * E, explore=True)
    assert planner.TRACES["plan"] == before, "act must compile once per config"


def test_penalty_lowers_values_and_zero_coef_is_the_min_pair():
    p = fresh().params
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    p["q"] = jax.tree_util.tree_map(lambda x: x + 0.3 * jax.random.normal(k[0], x.shape), p["q"])
    P = CFG.population
    z = jax.random.uniform(k[1], (P, CFG.latent_dim))
    acts = jax.random.uniform(k[2], (H, P, ACT_DIM), minval=-1, maxval=1)
    eps = jax.random.normal(k[3], (P, ACT_DIM))
    pair = jnp.array([0, 2])
    task = jnp.zeros((0,))

    @jax.jit
    def compute(p, z, acts, eps):  # jitted: eager op-by-op dispatch is slow on a busy CPU
        g0 = planner.estimate_value(p, CFG.replace(uncertainty_coef=0.0), z, acts, task, eps, pair)
        g1 = planner.estimate_value(p, CFG, z, acts, task, eps, pair)
        # by hand: discounted rewards + gamma^H min(Q_0, Q_2)(z_H, a_H), and the penalty
        ret, pen, zt = 0.0, 0.0, z
        for t in range(H):
            ret = ret + CFG.discount**t * model.reward(p, zt, acts[t], task)
            pen = pen + CFG.discount**t * jnp.std(model.Q(p["q"], zt, acts[t], task), 0, ddof=1)
            zt = model.next(p, zt, acts[t], task)
        aH = model.pi_sample(model.pi(p, zt, task), eps, CFG.min_std, CFG.policy_noise_clip)
        qH = model.Q(p["q"], zt, aH, task)
        ret = ret + CFG.discount**H * jnp.minimum(qH[0], qH[2])
        pen = pen + CFG.discount**H * jnp.std(qH, 0, ddof=1)
        return g0, g1, ret, pen

    g0, g1, ret, pen = compute(p, z, acts, eps)
    assert bool(jnp.all(g1 < g0))
    np.testing.assert_allclose(g0, ret, atol=1e-5)
    np.testing.assert_allclose(g0 - g1, pen, atol=1e-5)


@pytest.mark.slow
def test_planner_prefers_high_reward_actions(monkeypatch):
    """With a reward of 5 a_0 (the reward head replaced) the planned first action is > 0.5."""
    cfg = CFG.replace(uncertainty_coef=0.0, num_samples=128, num_elites=16, iterations=3)
    p = model.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    monkeypatch.setattr(model, "reward", lambda params, z, a, task: 5.0 * a[..., 0])
    obs = jax.random.normal(jax.random.PRNGKey(1), (2, OBS_DIM))
    noise = _noise(jax.random.PRNGKey(2), cfg, 2)
    out = jax.jit(planner._plan, static_argnames="cfg")(
        p,
        cfg,
        obs,
        jnp.zeros((2, 0)),
        jnp.zeros((2, cfg.horizon, ACT_DIM)),
        jnp.ones(2, bool),
        jnp.float32(0.0),
        noise,
    )
    assert bool(jnp.all(out.action[:, 0] > 0.5)), out.action


def test_act_policy():
    s = fresh()
    obs = np.ones((E, OBS_DIM), np.float32)
    _, a = agent.act_policy(s, CFG, obs, explore=False)
    z = model.encode(s.params, obs, jnp.zeros((E, 0)))
    np.testing.assert_allclose(a, model.pi(s.params, z, jnp.zeros((E, 0))), atol=1e-6)
    _, b = agent.act_policy(s, CFG, obs, explore=True)
    assert np.all(np.abs(np.asarray(b) - np.asarray(a)) <= CFG.policy_noise_clip + 1e-6)


# --- checkpoint and errors ------------------------------------------------------------------
def test_save_load_round_trip_and_resume(tmp_path):
    rng = np.random.default_rng(6)
    s, _ = agent.update(fresh(), CFG, _batch(rng))
    agent.save(tmp_path / "fowm", s, CFG, {"stage": "x"})
    loaded, cfg = agent.load(tmp_path / "fowm")
    assert cfg == CFG and isinstance(loaded, agent.FOWMState) and _leaves_equal(s, loaded)
    b = _batch(rng)
    assert _leaves_equal(agent.update(s, CFG, b)[0], agent.update(loaded, CFG, b)[0])


def test_bad_inputs_fail_clearly():
    rng = np.random.default_rng(7)
    s, b = fresh(), _batch(rng)
    with pytest.raises(ValueError, match="missing"):
        agent.update(s, CFG, {k: v for k, v in b.items() if k != "terminated"})
    with pytest.raises(ValueError, match="shape"):
        agent.update(s, CFG, {**b, "obs": b["obs"][:, :-1]})
    bad = b["reward"].copy()
    bad[0, 1] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        agent.update(s, CFG, {**b, "reward": bad})
    cond = CFG.replace(task_conditioning="all", num_tracks=2)
    sc = fresh(cfg=cond)
    with pytest.raises(ValueError, match="needs"):
        agent.update(sc, cond, b)
    with pytest.raises(ValueError, match="out of range"):
        agent.update(sc, cond, {**b, "track_id": np.full(8, 2), "source_id": np.zeros(8, int)})
    with pytest.raises(ValueError, match="prev_mean"):
        agent.act(s, CFG, np.zeros((2, OBS_DIM)), None, None, np.zeros((2, 1, ACT_DIM)), [True] * 2)
    for bad_cfg in (
        {"num_elites": 1000},
        {"num_q": 1},
        {"expectile": 0.0},
        {"task_conditioning": "x"},
    ):
        with pytest.raises(ValueError):
            CFG.replace(**bad_cfg)
    assert FOWMConfig.from_dict(CFG.to_dict()) == CFG
    assert preset("paper").num_pi_trajs == 51 and preset("paper").population == 563
