"""The jitted SAC update: critic descent, temperature direction, scan equivalence,
determinism, checkpoint round trip, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia import checkpoint
from pia.sac import agent
from pia.sac.config import TINY, SACConfig

OBS, ACT, B = 3, 1, 16  # Pendulum-sized, so test_sac_train reuses the compiled update
CFG = TINY


def _batch(seed: int = 0, k: int | None = None) -> dict:
    rng = np.random.default_rng(seed)
    lead = (B,) if k is None else (k, B)
    return {
        "obs": rng.normal(size=(*lead, OBS)).astype(np.float32),
        "action": rng.uniform(-1, 1, size=(*lead, ACT)).astype(np.float32),
        "reward": rng.normal(size=lead).astype(np.float32),
        "next_obs": rng.normal(size=(*lead, OBS)).astype(np.float32),
        "discount": (0.976 * (rng.uniform(size=lead) > 0.2)).astype(np.float32),
    }


def _leaves_equal(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    )


def test_one_update_lowers_the_critic_loss_on_its_batch():
    state = agent.init(jax.random.PRNGKey(0), CFG, OBS, ACT)
    batch = _batch()
    new, metrics = agent.update(state, CFG, batch)
    # Rebuild the step-3 target exactly as the update did (the noise it draws from the key,
    # updated policy and alpha, the pre-update target networks).
    noise = agent.draw_update_noise(state.key, B, ACT)
    target = agent.q_target(
        new.policy_params, state.target_q_params, new.log_alpha, batch, noise.next_eps, CFG
    )
    before, _ = agent.q_loss(state.q_params, batch["obs"], batch["action"], target)
    after, _ = agent.q_loss(new.q_params, batch["obs"], batch["action"], target)
    np.testing.assert_allclose(float(metrics["losses/q"]), float(before), rtol=1e-6)
    assert float(after) < float(before)


def test_target_networks_start_equal_and_move_by_tau():
    state = agent.init(jax.random.PRNGKey(1), CFG, OBS, ACT)
    assert _leaves_equal(state.q_params, state.target_q_params)
    new, _ = agent.update(state, CFG, _batch())
    for q, t_old, t_new in zip(
        *(
            jax.tree_util.tree_leaves(x)
            for x in (new.q_params, state.target_q_params, new.target_q_params)
        ),
        strict=True,
    ):
        want = (1 - CFG.tau) * np.asarray(t_old) + CFG.tau * np.asarray(q)
        np.testing.assert_allclose(np.asarray(t_new), want, rtol=1e-6, atol=1e-7)


def test_temperature_falls_when_entropy_exceeds_target():
    # Fresh policies have entropy far above -|A| for a tanh-Gaussian with sigma ~ 1, so the
    # first steps must lower alpha (grad of -log_alpha (H_target - H) is H - H_target > 0).
    state = agent.init(jax.random.PRNGKey(2), CFG, OBS, ACT)
    new, metrics = agent.update(state, CFG, _batch())
    assert float(metrics["train/entropy"]) > -ACT
    assert float(new.log_alpha) < float(state.log_alpha)


def test_update_many_equals_sequential_updates():
    state = agent.init(jax.random.PRNGKey(3), CFG, OBS, ACT)
    stack = _batch(seed=4, k=4)
    seq = state
    for i in range(4):
        seq, _ = agent.update(seq, CFG, {k: v[i] for k, v in stack.items()})
    scanned, _ = agent.update_many(state, CFG, stack)
    assert int(scanned.update_step) == 4
    for x, y in zip(
        jax.tree_util.tree_leaves(seq), jax.tree_util.tree_leaves(scanned), strict=True
    ):
        # XLA may fuse the scanned body differently: float32 rounding only.
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)


def test_same_seed_same_result_other_seed_differs():
    runs = []
    for seed in (7, 7, 8):
        state = agent.init(jax.random.PRNGKey(seed), CFG, OBS, ACT)
        for i in range(3):
            state, _ = agent.update(state, CFG, _batch(i))
        runs.append(state)
    assert _leaves_equal(runs[0], runs[1])
    assert not _leaves_equal(runs[0].policy_params, runs[2].policy_params)


def test_checkpoint_round_trip_continues_bit_identically(tmp_path):
    state = agent.init(jax.random.PRNGKey(5), CFG, OBS, ACT)
    for i in range(2):
        state, _ = agent.update(state, CFG, _batch(i))
    checkpoint.save(tmp_path / "sac", state, {"sac_config": CFG.to_dict()})
    loaded = checkpoint.load(tmp_path / "sac", agent.init(jax.random.PRNGKey(0), CFG, OBS, ACT))
    assert SACConfig.from_dict(checkpoint.load_meta(tmp_path / "sac")["sac_config"]) == CFG
    a, b = state, agent.SACState(*loaded)
    for i in range(2, 4):
        a, _ = agent.update(a, CFG, _batch(i))
        b, _ = agent.update(b, CFG, _batch(i))
    assert _leaves_equal(a, b)
    obs = jnp.asarray(_batch(9)["obs"])
    np.testing.assert_array_equal(
        np.asarray(agent.act(a.policy_params, obs, a.key, CFG)),
        np.asarray(agent.act(b.policy_params, obs, b.key, CFG)),
    )


def test_actions_are_in_range_and_deterministic_is_tanh_mu():
    assert ACT == 1  # the squashing of several dims is tested in test_sac_squashed
    state = agent.init(jax.random.PRNGKey(6), CFG, OBS, ACT)
    obs = jnp.asarray(_batch()["obs"]) * 50.0
    a = np.asarray(agent.act(state.policy_params, obs, state.key, CFG))
    assert a.shape == (B, ACT) and np.all(np.abs(a) <= 1.0)
    d1 = agent.act(state.policy_params, obs, jax.random.PRNGKey(1), CFG, True)
    d2 = agent.act(state.policy_params, obs, jax.random.PRNGKey(2), CFG, True)
    np.testing.assert_array_equal(np.asarray(d1), np.asarray(d2))


def test_bad_batches_and_configs_are_refused():
    batch = _batch()
    agent.validate_batch(batch, OBS, ACT)
    bad = {**batch, "reward": batch["reward"].copy()}
    bad["reward"][3] = np.nan
    with pytest.raises(ValueError, match="reward.*not finite"):
        agent.validate_batch(bad, OBS, ACT)
    with pytest.raises(ValueError, match="discount"):
        agent.validate_batch({k: v for k, v in batch.items() if k != "discount"}, OBS, ACT)
    with pytest.raises(ValueError, match="action.*shape"):
        agent.validate_batch({**batch, "action": batch["action"][:, [0, 0]]}, OBS, ACT)
    with pytest.raises(ValueError, match="tail_discount"):
        SACConfig(tail_discount="gamma_n")
    with pytest.raises(ValueError, match="gamma"):
        SACConfig(gamma=1.5)
    with pytest.raises(ValueError, match="unknown"):
        SACConfig.from_dict({"batch_size": 3, "lr": 1.0})
