"""FOWM's loss terms as pure functions of time-major arrays ([F] `update`, `update_pi`;
reference/fowm.md "Update"). Shapes: H horizon, B batch, L latent, K Qs, A actions.

Every term is a per-sequence sum over t of rho^t times a per-step error, as [F]; the agent
averages over the batch and divides by H ([F] scales the gradient by 1/H).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from pia.iql.losses import awr_weights, expectile_loss

__all__ = [
    "awr_weights",
    "consistency_loss",
    "expectile_loss",
    "policy_loss",
    "q_loss",
    "reward_loss",
    "rho_weights",
    "td_target",
    "v_loss",
]


def rho_weights(rho: float, horizon: int) -> jax.Array:
    """(H,) rho^t, t = 0..H-1."""
    return rho ** jnp.arange(horizon, dtype=jnp.float32)


def td_target(reward: jax.Array, terminated: jax.Array, next_v: jax.Array, discount: float):
    """y_t = r_t + gamma (1 - terminated_t) V(h(o_{t+1})), no gradient: (H, B)."""
    return jax.lax.stop_gradient(reward + discount * (1.0 - terminated) * next_v)


def consistency_loss(z_pred: jax.Array, z_target: jax.Array, rho: float) -> jax.Array:
    """(B,) sum_t rho^t mean_L (d-rollout z_{t+1} - target encoder h'(o_{t+1}))^2."""
    err = jnp.mean((z_pred - jax.lax.stop_gradient(z_target)) ** 2, axis=-1)  # (H, B)
    return jnp.sum(rho_weights(rho, err.shape[0])[:, None] * err, axis=0)


def reward_loss(r_pred: jax.Array, reward: jax.Array, rho: float) -> jax.Array:
    """(B,) sum_t rho^t (R(z_t, a_t) - r_t)^2."""
    return jnp.sum(rho_weights(rho, reward.shape[0])[:, None] * (r_pred - reward) ** 2, axis=0)


def q_loss(q_pred: jax.Array, target: jax.Array, rho: float) -> jax.Array:
    """(B,) sum_k sum_t rho^t (Q_k(z_t, a_t) - y_t)^2; q_pred (K, H, B), target (H, B)."""
    err = jnp.sum((q_pred - target[None]) ** 2, axis=0)  # (H, B)
    return jnp.sum(rho_weights(rho, err.shape[0])[:, None] * err, axis=0)


def v_loss(v_pred: jax.Array, v_target: jax.Array, expectile: float, rho: float) -> jax.Array:
    """(B,) sum_t rho^t L2_tau(sg min2 Q'(z_t, a_t) - V(z_t)) (IQL Eq. 5 on latents)."""
    err = expectile_loss(jax.lax.stop_gradient(v_target) - v_pred, expectile)  # (H, B)
    return jnp.sum(rho_weights(rho, err.shape[0])[:, None] * err, axis=0)


def policy_loss(pi_action: jax.Array, action: jax.Array, weights: jax.Array, rho: float):
    """AWR ([F] update_pi): -(1/H) sum_t rho^t mean_b w_tb log N(a_tb; pi(z_tb), I), with
    log N(a; mu, I) = -|a - mu|^2 / 2 - (A/2) log 2 pi. pi_action, action (H, B, A); w (H, B)."""
    A = action.shape[-1]
    log_prob = -0.5 * jnp.sum((pi_action - action) ** 2, axis=-1) - 0.5 * A * math.log(
        2.0 * math.pi
    )  # (H, B)
    per_t = jnp.mean(jax.lax.stop_gradient(weights) * log_prob, axis=1)  # (H,)
    return -jnp.mean(rho_weights(rho, per_t.shape[0]) * per_t)
