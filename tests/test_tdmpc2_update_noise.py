"""`agent.update` is `agent.update_with_noise` on the noise `draw_update_noise` draws from the
state key (pia/tdmpc2/update_noise.py): the path the update golden and a port use is the
update the agent trains with. The same JAX code on the same draws, compiled by XLA as two
programs (noise drawn inside, or given), so equal to float32 rounding, not bit for bit
(measured <= 3e-8 in the weights over 5 steps); the next key and the step are equal exactly.
The golden config and shapes (pia.golden.tdmpc2), so both updates compile once per session."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent_step_helpers import assert_same_step

from pia.golden import tdmpc2 as gt
from pia.tdmpc2 import agent

CFG = gt.golden_config()
OBS_DIM, ACT_DIM, B = gt.OBS_DIM, gt.ACT_DIM, CFG.batch_size


def _copy(tree):
    return jax.tree_util.tree_map(jnp.copy, tree)


@pytest.fixture(scope="module")
def batch():
    x = gt.golden_inputs(CFG)
    return {k[6:]: v for k, v in x.items() if k.startswith("batch_")}


def test_update_is_update_with_its_drawn_noise(batch):
    """Two steps (the second from non-zero Adam moments and an advanced key). A wrong draw
    (one dropout unit, another Q pair) moves some weight by ~lr = 3e-4, far above 1e-6."""
    s0 = agent.init(jax.random.PRNGKey(3), CFG, OBS_DIM, ACT_DIM)
    a, b = _copy(s0), _copy(s0)
    for step in range(2):
        noise = agent.draw_update_noise(b.key, CFG, B, ACT_DIM)
        a, ma = agent.update(a, CFG, batch)
        b, mb = agent.update_with_noise(b, CFG, batch, noise)
        assert np.array_equal(np.asarray(a.key), np.asarray(b.key)) and int(a.step) == int(b.step)
        assert_same_step(a, b, ma, mb, step)
    assert int(b.step) == 2 and not np.array_equal(np.asarray(b.key), np.asarray(s0.key))


def test_the_noise_has_the_documented_shapes_and_draws():
    noise = agent.draw_update_noise(jax.random.PRNGKey(0), CFG, B, ACT_DIM)
    H, K, M = CFG.horizon, CFG.num_q, CFG.mlp_dim
    shapes = {k: np.shape(v) for k, v in noise._asdict().items()}
    assert shapes == {
        "next_eps": (H, B, ACT_DIM),
        "target_pair": (2,),
        "q_keep": (K, H, B, M),
        "pi_eps": (H + 1, B, ACT_DIM),
        "pi_q_keep": (2, H + 1, B, M),
        "pi_pair": (2,),
    }
    for pair in (noise.target_pair, noise.pi_pair):
        assert pair[0] != pair[1] and 0 <= min(pair) and max(pair) < K
    assert noise.q_keep.dtype == bool and 0 < (~np.asarray(noise.q_keep)).sum() < 0.05 * (
        noise.q_keep.size
    ), "dropout 0.01 drops about 1 %"


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("next_eps", np.zeros((1, 2)), "'next_eps' has shape"),
        ("pi_eps", np.full((CFG.horizon + 1, B, ACT_DIM), np.nan), "pi_eps has .* non-finite"),
        ("q_keep", np.ones((CFG.num_q, CFG.horizon, B, CFG.mlp_dim)), "must be bool"),
        ("target_pair", np.array([1, 1]), "two distinct Qs"),
        ("pi_pair", np.array([0, CFG.num_q]), "out of range"),
    ],
)
def test_bad_noise_is_refused_by_name(batch, field, value, message):
    noise = agent.draw_update_noise(jax.random.PRNGKey(0), CFG, B, ACT_DIM)
    state = agent.init(jax.random.PRNGKey(0), CFG, OBS_DIM, ACT_DIM)
    with pytest.raises(ValueError, match=message):
        agent.update_with_noise(state, CFG, batch, noise._replace(**{field: value}))
