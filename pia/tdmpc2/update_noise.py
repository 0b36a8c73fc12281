"""Every random number of one TD-MPC2 update as arrays (`UpdateNoise`), so a port reproduces
`agent.update` without JAX's PRNG (golden/tdmpc2/, reference/porting.md step 7).

`agent.update` is `agent.update_with_noise` on `draw_update_noise(state.key, ...)`: the state
key is split into 7 as it always was (the first becomes the next state key, the other six give
the six fields below, in this order), the draws are exactly the ones the key-based update
made, and both run the same code (`agent._apply`). `agent.update` draws inside its own XLA
program, as before, so its numbers are bit-identical to the update before this module; the
two programs round differently in the last bits (XLA fuses them apart), so update and
update_with_noise agree to float32 rounding (measured <= 3e-8 in the weights over 5 steps;
tests/test_tdmpc2_update_noise.py holds 1e-6), not bit for bit. The next key and the step are
equal exactly.

Shapes: H horizon, B batch, A action, K num_q, M mlp_dim (the width of a Q's first hidden
layer, where [T] puts its dropout).
"""

from __future__ import annotations

from typing import NamedTuple

import jax

from pia.tdmpc2 import nets
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import TDMPC2Config

NUM_KEYS = 7
"""`jax.random.split(state.key, 7)`: the next state key, then one key per UpdateNoise field."""


class UpdateNoise(NamedTuple):
    """The random draws of one update (leading axes as `agent.update` uses them)."""

    next_eps: jax.Array
    """(H, B, A) float32 N(0, 1): pi's noise at the TD target's next latents z'_1..z'_H."""
    target_pair: jax.Array
    """(2,) int32: the two distinct target Qs whose minimum bootstraps the TD target."""
    q_keep: jax.Array
    """(K, H, B, M) bool: dropout keep masks of the K online Qs in the value loss (keep
    probability 1 - cfg.dropout; a kept unit is scaled by 1 / (1 - dropout))."""
    pi_eps: jax.Array
    """(H+1, B, A) float32 N(0, 1): pi's noise at the stopped latents z_0..z_H (policy loss)."""
    pi_q_keep: jax.Array
    """(2, H+1, B, M) bool: dropout keep masks of the two Qs of the policy loss."""
    pi_pair: jax.Array
    """(2,) int32: the two distinct (updated) online Qs averaged in the policy loss."""


def shapes(cfg: TDMPC2Config, batch_size: int, act_dim: int) -> dict[str, tuple[int, ...]]:
    """Field -> shape of the UpdateNoise of a batch of `batch_size` sequences."""
    H, B, A, K, M = cfg.horizon, batch_size, act_dim, cfg.num_q, cfg.mlp_dim
    return {
        "next_eps": (H, B, A),
        "target_pair": (2,),
        "q_keep": (K, H, B, M),
        "pi_eps": (H + 1, B, A),
        "pi_q_keep": (2, H + 1, B, M),
        "pi_pair": (2,),
    }


def next_key(key: jax.Array) -> jax.Array:
    """The state key after one update."""
    return jax.random.split(key, NUM_KEYS)[0]


def draw_update_noise(
    key: jax.Array, cfg: TDMPC2Config, batch_size: int, act_dim: int
) -> UpdateNoise:
    """The noise `agent.update` draws from the state key `key` (the key before the update)."""
    _, k_next, k_pair, k_drop, k_pi, k_pi_drop, k_pi_pair = jax.random.split(key, NUM_KEYS)
    s = shapes(cfg, batch_size, act_dim)
    return UpdateNoise(
        next_eps=jax.random.normal(k_next, s["next_eps"]),
        target_pair=wm.pick_two(k_pair, cfg.num_q),
        q_keep=nets.dropout_masks(k_drop, cfg.num_q, s["q_keep"][1:], cfg.dropout),
        pi_eps=jax.random.normal(k_pi, s["pi_eps"]),
        pi_q_keep=nets.dropout_masks(k_pi_drop, 2, s["pi_q_keep"][1:], cfg.dropout),
        pi_pair=wm.pick_two(k_pi_pair, cfg.num_q),
    )
