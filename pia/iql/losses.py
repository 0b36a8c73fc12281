"""IQL's loss terms as pure functions of arrays (Kostrikov et al. 2021, Eqs. 5-7; official
`critic.py`, `actor.py`). FOWM's V and AWR policy reuse them (pia.fowm)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def expectile_loss(diff: jax.Array, expectile: float) -> jax.Array:
    """L2_tau(u) = |tau - 1(u < 0)| u^2 elementwise, u = target - prediction (IQL Eq. 5):
    weight tau where u > 0, 1 - tau otherwise (u = 0 takes 1 - tau, as the official code)."""
    weight = jnp.where(diff > 0, expectile, 1.0 - expectile)
    return weight * diff**2


def awr_weights(q: jax.Array, v: jax.Array, beta: float, max_weight: float) -> jax.Array:
    """min(exp(beta (Q - V)), max_weight), no gradient (IQL Eq. 7, official cap 100)."""
    return jax.lax.stop_gradient(jnp.minimum(jnp.exp(beta * (q - v)), max_weight))


def q_target(reward: jax.Array, discount: jax.Array, next_v: jax.Array) -> jax.Array:
    """y = r + discount V(s'), discount = gamma (1 - terminated), no gradient (IQL Eq. 6)."""
    return jax.lax.stop_gradient(reward + discount * next_v)


def gaussian_log_prob(action: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log N(a; mean, diag exp(log_std)^2) summed over the last axis: (..., A) -> (...)."""
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std, axis=-1) - 0.5 * action.shape[-1] * math.log(
        2.0 * math.pi
    )
