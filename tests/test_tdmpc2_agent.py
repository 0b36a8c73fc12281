"""World model, planner and agent of pia.tdmpc2 on the tiny preset.

Compilations are the cost here, so every test shares one config (one `plan`, one `update`).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.tdmpc2 import agent, planner
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import preset

# The golden config and shapes (pia.golden.tdmpc2), so `plan` compiles once per session.
CFG = preset("tiny", num_tracks=3)
OBS_DIM, ACT_DIM, E = 6, 2, 4
TRACKS, SOURCES = [0, 1, 2, 1], [0, 1, 0, 1]


def _copy(tree):
    return jax.tree_util.tree_map(jnp.copy, tree)


def _equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


class Episodes:
    """Whole episodes in memory and uniform (H+1)-step windows that never cross an episode
    end, in the store's SequenceSampler batch layout (reference/interfaces.md)."""

    def __init__(self, horizon: int):
        self.horizon, self.episodes = horizon, []

    def add(self, obs, action, reward, terminated: bool, track_id: int) -> None:
        term = np.zeros(len(reward), np.float32)
        term[-1] = float(terminated)
        obs, action, reward = (np.asarray(x, np.float32) for x in (obs, action, reward))
        self.episodes.append(dict(obs=obs, action=action, reward=reward, terminated=term,
                                  track_id=track_id))  # fmt: skip

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        H = self.horizon
        starts = np.array([len(e["reward"]) - H + 1 for e in self.episodes])
        ep = rng.choice(len(starts), size=n, p=starts / starts.sum())
        t0 = (rng.random(n) * starts[ep]).astype(np.int64)
        rows = [(self.episodes[i], t) for i, t in zip(ep, t0, strict=True)]
        out = {k: np.stack([e[k][t : t + H + (k == "obs")] for e, t in rows])
               for k in ("obs", "action", "reward", "terminated")}  # fmt: skip
        out["track_id"] = np.array([e["track_id"] for e, _ in rows], np.int32)
        out["source_id"] = np.zeros(n, np.int32)
        return out


@pytest.fixture(scope="module")
def buffer():
    """Episodes from a made-up linear system, so the world model has something to fit."""
    rng = np.random.default_rng(0)
    buf = Episodes(CFG.horizon)
    for ep in range(4):
        T = 20 + 5 * ep
        act = rng.uniform(-1, 1, (T, ACT_DIM))
        obs = np.cumsum(
            np.concatenate([rng.normal(size=(1, OBS_DIM)), np.zeros((T, OBS_DIM))]), axis=0
        )
        obs[1:, :ACT_DIM] += np.cumsum(act, axis=0)
        buf.add(obs, act, -np.abs(obs[1:, 0]), terminated=ep == 3, track_id=ep % 2)
    return buf


@pytest.fixture(scope="module")
def batch(buffer):
    return buffer.sample(np.random.default_rng(1), CFG.batch_size)


def fresh_state(seed=0):
    return agent.init(jax.random.PRNGKey(seed), CFG, OBS_DIM, ACT_DIM)


def test_sequences_stay_within_one_episode(buffer):
    b = buffer.sample(np.random.default_rng(2), 256)
    assert b["obs"].shape == (256, CFG.horizon + 1, OBS_DIM)
    # terminated only ever at the last step of a window (the episode end)
    assert not b["terminated"][:, :-1].any()
    starts = {tuple(np.round(e["obs"][0], 6)) for e in buffer.episodes}
    inner = {tuple(np.round(o, 6)) for o in b["obs"][:, 1:].reshape(-1, OBS_DIM)}
    assert not starts & inner, "a window crossed into the start of another episode"


def test_zero_init_heads_decode_zero_and_param_counts():
    params = fresh_state().params
    z = jnp.full((3, CFG.latent_dim), 1.0 / CFG.simnorm_dim)
    a = jnp.zeros((3, ACT_DIM))
    task = wm.task_vector(CFG, jnp.zeros(3, int), jnp.zeros(3, int))
    np.testing.assert_allclose(wm.Q_values(wm.reward(params, CFG, z, a, task), CFG), 0, atol=1e-5)
    np.testing.assert_allclose(wm.Q_values(wm.Q(params["q"], CFG, z, a, task), CFG), 0, atol=1e-5)
    from pia.tdmpc2.nets import num_params

    def count(name):  # shapes only: eval_shape runs no computation
        return num_params(
            jax.eval_shape(lambda k: wm.init(k, preset(name), 125, 3), jax.random.PRNGKey(0))
        )

    paper, small = count("paper"), count("small")
    assert 4.5e6 < paper < 5.5e6 and 0.8e6 < small < 1.3e6


def test_task_conditioning_reaches_every_component():
    params = fresh_state().params
    obs = jnp.ones((2, OBS_DIM))
    a = jnp.full((2, ACT_DIM), 0.3)
    task = wm.task_vector(CFG, jnp.array([0, 1]), jnp.array([1, 1]))  # same obs, two tracks
    assert task.shape == (2, CFG.num_tracks + CFG.num_sources)
    z = wm.encode(params, CFG, obs, task)
    assert not np.allclose(z[0], z[1])
    z_same = jnp.broadcast_to(z[0], z.shape)
    for out in (wm.next(params, CFG, z_same, a, task), wm.pi(params, CFG, z_same, task, None)[0]):
        assert not np.allclose(out[0], out[1])
    none = CFG.replace(task_conditioning="none")
    p0 = wm.init(jax.random.PRNGKey(0), none, OBS_DIM, ACT_DIM)
    t0 = wm.task_vector(none, jnp.array([0, 1]), jnp.array([0, 1]))
    z0 = wm.encode(p0, none, obs, t0)
    np.testing.assert_array_equal(z0[0], z0[1])


def test_policy_actions_and_log_std_bounds():
    params = fresh_state().params
    z = jax.random.dirichlet(jax.random.PRNGKey(0), jnp.ones(CFG.simnorm_dim), (64, 2)).reshape(
        64, CFG.latent_dim
    )
    task = wm.task_vector(CFG, jnp.zeros(64, int), jnp.zeros(64, int))
    a, info = wm.pi(params, CFG, z, task, jax.random.PRNGKey(1))
    assert float(jnp.abs(a).max()) <= 1.0
    assert float(info.log_std.min()) >= CFG.log_std_min and float(info.log_std.max()) <= 2.0
    np.testing.assert_allclose(
        info.scaled_entropy,
        -ACT_DIM * (info.log_prob + jnp.sum(jnp.log(jax.nn.relu(1 - a**2) + 1e-6), -1)),
        rtol=1e-4,
        atol=1e-4,
    )


def test_warm_start_shift_and_reset():
    prev = jnp.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(
        planner.warm_start(prev, jnp.bool_(False)), [[2, 3], [4, 5], [0, 0]]
    )
    np.testing.assert_array_equal(planner.warm_start(prev, jnp.bool_(True)), np.zeros((3, 2)))


def test_mppi_finds_the_optimum_of_a_toy_model():
    """z_{t+1} = z_t + a_t from z_0 = 0, reward -|z_{t+1} - g|^2: the best plan is a_0 = g,
    then stay (a_t = 0)."""
    cfg = preset("small", num_samples=256, num_elites=32, num_pi_trajs=8)
    goal = jnp.array([0.6, -0.4])

    def value_fn(actions, noise):  # (H, N, A) -> (N,); this toy value uses no noise
        z = jnp.cumsum(actions, axis=0)
        return -jnp.sum((z - goal) ** 2, axis=(0, 2))

    pi_actions = jnp.zeros((cfg.horizon, cfg.num_pi_trajs, 2))
    noise = planner.draw_noise(jax.random.PRNGKey(0), cfg, 2)
    run = jax.jit(
        lambda n: planner.mppi(
            value_fn, n.pairs, pi_actions, jnp.zeros((3, 2)), n.gauss, n.gumbel, cfg
        )
    )
    action, mean, std, value = run(noise)
    np.testing.assert_allclose(mean[0], goal, atol=0.05)
    np.testing.assert_allclose(mean[1:], 0.0, atol=0.1)
    np.testing.assert_allclose(action, goal, atol=0.15)
    assert float(value) > -0.05


def test_uncertainty_forms_reduce_to_none_at_zero_coefficient_and_penalise_otherwise():
    params = fresh_state().params
    k1, k2 = jax.random.split(jax.random.PRNGKey(3))
    params["q"][-1]["w"] = 0.5 * jax.random.normal(k1, params["q"][-1]["w"].shape)
    params["reward"][-1]["w"] = 0.5 * jax.random.normal(k2, params["reward"][-1]["w"].shape)
    n = 16
    z = jax.random.dirichlet(jax.random.PRNGKey(4), jnp.ones(CFG.simnorm_dim), (n, 2)).reshape(
        n, CFG.latent_dim
    )
    actions = jax.random.uniform(jax.random.PRNGKey(5), (CFG.horizon, n, ACT_DIM), minval=-1)
    task = wm.task_vector(CFG, jnp.int32(0), jnp.int32(1))
    key = jax.random.PRNGKey(6)
    values = {}
    variants = [("none", 0.0), ("tdmpc2", 0.0), ("tdmpc2", 0.5), ("fowm", 0.0), ("fowm", 0.5)]
    for form, coef in variants:
        cfg = CFG.replace(uncertainty=form, uncertainty_coef=coef)
        values[form, coef] = np.asarray(planner.estimate_value(params, cfg, z, actions, task, key))
    for form in ("tdmpc2", "fowm"):
        np.testing.assert_allclose(values[form, 0.0], values["none", 0.0], rtol=1e-5, atol=1e-5)
        gap = values[form, 0.0] - values[form, 0.5]
        assert (gap > 0).all(), f"{form}: penalty must lower every value, got {gap.min()}"
    # FOWM at H steps plus the terminal: coef * sum_t gamma^t std_k Q_k(z_t, a_t) + ...
    q0 = wm.Q_values(wm.Q(params["q"], CFG, z, actions[0], task), CFG)  # (K, n)
    assert (values["fowm", 0.0] - values["fowm", 0.5] >= 0.5 * np.std(q0, 0, ddof=1) - 1e-5).all()


def test_update_compiles_once_learns_and_is_deterministic(batch):
    before = agent.TRACES["update"]
    s1, s2 = fresh_state(), fresh_state()
    assert _equal(s1, s2)
    hist = []
    for i in range(30):
        s1, m1 = agent.update(s1, CFG, batch)
        hist.append(float(m1["train/wm_loss"]))
        if i < 3:
            s2, m2 = agent.update(s2, CFG, batch)
    assert agent.TRACES["update"] - before <= 1
    assert hist[-1] < hist[0], f"world-model loss did not fall: {hist[0]} -> {hist[-1]}"
    assert all(np.isfinite(float(v)) for v in m1.values())
    s3 = fresh_state()
    for _ in range(3):
        s3, m3 = agent.update(s3, CFG, batch)
    assert _equal(s2, s3) and _equal(m2, m3)


def test_act_compiles_once_is_deterministic_and_respects_warm_start():
    s = fresh_state()
    obs = np.random.default_rng(0).normal(size=(E, OBS_DIM))
    mean = agent.initial_mean(CFG, E, ACT_DIM)
    s, out = agent.act(s, CFG, obs, TRACKS, SOURCES, mean, [True] * E)
    before = planner.TRACES["plan"]
    for explore in (True, False):
        s, out = agent.act(
            s, CFG, obs + 1, TRACKS[::-1], SOURCES, out.mean, [False, True] * 2, explore
        )
    assert planner.TRACES["plan"] == before, "plan recompiled for new values of the same shape"
    assert out.action.shape == (E, ACT_DIM) and out.mean.shape == (E, CFG.horizon, ACT_DIM)
    assert float(jnp.abs(out.action).max()) <= 1.0
    _, again = agent.act(fresh_state(), CFG, obs, TRACKS, SOURCES, mean, [True] * E)
    _, first = agent.act(fresh_state(), CFG, obs, TRACKS, SOURCES, mean, [True] * E)
    assert _equal(again, first)


def test_checkpoint_resume_is_bit_identical(batch, tmp_path):
    s = fresh_state(1)
    s, _ = agent.update(s, CFG, batch)
    agent.save(tmp_path / "ckpt", s, CFG)
    straight, _ = agent.update(_copy(s), CFG, batch)
    loaded, cfg = agent.load(tmp_path / "ckpt")
    assert cfg == CFG
    resumed, _ = agent.update(loaded, CFG, batch)
    assert _equal(straight, resumed)


def test_bad_inputs_raise_clear_errors(batch, tmp_path):
    s = fresh_state()
    bad = {**batch, "obs": batch["obs"].copy()}
    bad["obs"][0, 1, 2] = np.nan
    with pytest.raises(ValueError, match="obs has 1 non-finite"):
        agent.update(s, CFG, bad)
    with pytest.raises(ValueError, match="track_id out of range"):
        agent.update(s, CFG, {**batch, "track_id": batch["track_id"] + 5})
    with pytest.raises(ValueError, match="missing"):
        agent.update(s, CFG, {k: v for k, v in batch.items() if k != "reward"})
    with pytest.raises(ValueError, match="shape"):
        agent.update(s, CFG, {**batch, "action": batch["action"][:, :1]})
    with pytest.raises(ValueError, match="prev_mean"):
        agent.act(s, CFG, np.zeros((E, OBS_DIM)), TRACKS, SOURCES, np.zeros((E, 9, 2)), [1] * E)
    agent.save(tmp_path / "c", s, CFG)
    (tmp_path / "c.json").write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="format"):
        agent.load(tmp_path / "c")


def test_act_policy_bounds_and_deterministic_evaluation():
    s = fresh_state()
    obs = np.random.default_rng(3).normal(size=(E, OBS_DIM))
    s, a1 = agent.act_policy(s, CFG, obs, TRACKS, SOURCES, explore=False)
    s, a2 = agent.act_policy(s, CFG, obs, TRACKS, SOURCES, explore=False)
    s, a3 = agent.act_policy(s, CFG, obs, TRACKS, SOURCES, explore=True)
    np.testing.assert_array_equal(a1, a2)
    assert a3.shape == (E, ACT_DIM) and float(jnp.abs(a3).max()) <= 1.0
    assert not np.allclose(a1, a3)


def test_finetuning_lr_scale_scales_the_world_model_step_and_nothing_else(batch):
    """`finetune.lr_scale` (pia.pipeline.finetune.finetune_update_config): the same first
    update at a tenth of the rates moves every world-model parameter a tenth as far (Adam's
    first step is lr * g / (|g| + eps), the same g from the same state and batch); the config
    is returned as it is for 1, so the default run's updates are unchanged."""
    from pia.pipeline.finetune import finetune_update_config

    assert finetune_update_config(CFG, 1.0) is CFG
    small = finetune_update_config(CFG, 0.1)
    assert (small.lr, small.enc_lr) == (CFG.lr * 0.1, CFG.enc_lr * 0.1)
    assert small.replace(lr=CFG.lr, enc_lr=CFG.enc_lr) == CFG
    start = fresh_state()
    full, _ = agent.update(_copy(start), CFG, batch)
    tenth, _ = agent.update(_copy(start), small, batch)
    moved = 0
    for name in ("encoder", "dynamics", "reward", "q"):
        trees = (start.params[name], full.params[name], tenth.params[name])
        for p0, p1, p2 in zip(*map(jax.tree_util.tree_leaves, trees), strict=True):
            d1, d2 = np.asarray(p1) - np.asarray(p0), np.asarray(p2) - np.asarray(p0)
            np.testing.assert_allclose(d2, 0.1 * d1, rtol=2e-3, atol=1e-9)
            moved += int(np.count_nonzero(d1))
    assert moved > 0
