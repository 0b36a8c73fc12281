"""SAC's randomness as arrays: `act` and `update` equal `act_with_noise` and
`update_with_noise` on the noise they draw from their keys (the path the golden file
golden/sac/ and a port use): the same JAX code on the same draws, compiled by XLA as two
programs, so equal to float32 rounding (the action here bit for bit); the next key and the
step count exactly. The golden config and shapes (pia.golden.sac), so each function compiles
once per session."""

import jax
import jax.numpy as jnp
import numpy as np
from agent_step_helpers import assert_same_step

from pia.golden import sac as gs
from pia.sac import agent

CFG = gs.golden_config()


def _batch(x):
    return {
        "obs": x["obs"],
        "action": x["action"],
        "reward": x["batch_reward"],
        "next_obs": x["batch_next_obs"],
        "discount": x["batch_discount"],
    }


def test_act_is_act_with_its_drawn_noise():
    state, x = gs.golden_state(CFG), gs.golden_inputs(CFG)
    key = jax.random.PRNGKey(11)
    eps = jax.random.normal(key, x["action"].shape, jnp.float32)
    a = agent.act(state.policy_params, x["obs"], key, CFG)
    b = agent.act_with_noise(state.policy_params, x["obs"], eps, CFG)
    assert np.array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(a), np.asarray(agent.act_with_noise(
        state.policy_params, x["obs"], -eps, CFG)))  # fmt: skip


def test_update_is_update_with_its_drawn_noise():
    """Two steps (the second from non-zero Adam moments and an advanced key). Another draw
    moves the weights by ~lr = 3e-4 (tests/test_agent_golden.py), far above 1e-6."""
    s0, x = gs.golden_state(CFG), gs.golden_inputs(CFG)
    batch = _batch(x)
    a, b = s0, s0
    for step in range(2):
        noise = agent.draw_update_noise(b.key, gs.BATCH, gs.ACT_DIM)
        if step == 0:  # the golden file stores exactly this draw
            np.testing.assert_array_equal(np.asarray(noise.pi_eps), x["update_noise_pi_eps"])
        a, ma = agent.update(a, CFG, batch)
        b, mb = agent.update_with_noise(b, CFG, batch, noise)
        assert np.array_equal(np.asarray(a.key), np.asarray(b.key))
        assert_same_step(a, b, ma, mb, step)
    assert int(b.update_step) == 2
