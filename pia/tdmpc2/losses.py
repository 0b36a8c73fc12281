"""The TD-MPC2 losses as pure functions of arrays (reference/tdmpc2.md, "Losses").

Time-major shapes: H horizon, B batch, L latent, K Qs, bins num_bins. Step t is weighted
rho ** t; the world-model terms divide by H (and K), as [T] `_update` does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from pia.tdmpc2.math import soft_ce


def rho_weights(rho: float, length: int) -> jax.Array:
    """(length,) temporal weights rho ** t."""
    return rho ** jnp.arange(length, dtype=jnp.float32)


def consistency_loss(z_pred: jax.Array, z_target: jax.Array, rho: float) -> jax.Array:
    """(1/H) sum_t rho^t MSE(z_pred_t, z_target_t); (H, B, L) each, target already stopped."""
    mse = jnp.mean((z_pred - z_target) ** 2, axis=(1, 2))  # (H,)
    return jnp.mean(rho_weights(rho, z_pred.shape[0]) * mse)


def reward_loss(
    logits: jax.Array, reward: jax.Array, rho: float, vmin: float, vmax: float
) -> jax.Array:
    """(1/H) sum_t rho^t mean_b CE(R logits (H, B, bins), two_hot(r (H, B)))."""
    ce = jnp.mean(soft_ce(logits, reward, vmin, vmax), axis=1)  # (H,)
    return jnp.mean(rho_weights(rho, logits.shape[0]) * ce)


def value_loss(
    q_logits: jax.Array, td_target: jax.Array, rho: float, vmin: float, vmax: float
) -> jax.Array:
    """(1/(H K)) sum_t sum_k rho^t mean_b CE(Q_k logits (K, H, B, bins), two_hot(y (H, B)))."""
    ce = jnp.mean(soft_ce(q_logits, td_target[None], vmin, vmax), axis=(0, 2))  # (H,)
    return jnp.mean(rho_weights(rho, q_logits.shape[1]) * ce)


def td_target(
    reward: jax.Array, terminated: jax.Array, next_q: jax.Array, discount: float
) -> jax.Array:
    """y = r + gamma (1 - terminated) Q(z', a'): (H, B) each; next_q is min of two target Qs."""
    return reward + discount * (1.0 - terminated) * next_q


def update_scale(scale: jax.Array, q0: jax.Array, tau: float) -> jax.Array:
    """Running value scale S <- S + tau (max(P95 - P5 of q0 (B,), 1) - S) ([T] RunningScale)."""
    spread = jnp.percentile(q0, 95.0) - jnp.percentile(q0, 5.0)  # linear interpolation
    return scale + tau * (jnp.maximum(spread, 1.0) - scale)


def policy_loss(
    q: jax.Array, entropy: jax.Array, scale: jax.Array, entropy_coef: float, rho: float
) -> jax.Array:
    """mean_t rho^t mean_b -(alpha * entropy + q / S) over H + 1 latents; (H+1, B) inputs
    (entropy: the config's `entropy_form`, PolicyInfo.entropy).

    Like [T], the mean over t is not divided by sum rho^t.
    """
    per_t = jnp.mean(-(entropy_coef * entropy + q / scale), axis=1)  # (H+1,)
    return jnp.mean(rho_weights(rho, q.shape[0]) * per_t)


def bc_loss(mean_action: jax.Array, data_action: jax.Array, rho: float) -> jax.Array:
    """mean_t rho^t mean_b mean_A (tanh(mu) - a)^2 over the H latents that have a data action;
    (H, B, A) inputs (TD3+BC's behaviour-cloning term on the prior's deterministic action)."""
    per_t = jnp.mean(jnp.square(mean_action - data_action), axis=(1, 2))  # (H,)
    return jnp.mean(rho_weights(rho, mean_action.shape[0]) * per_t)


def termination_loss(logits: jax.Array, terminated: jax.Array) -> jax.Array:
    """mean BCE(sigmoid(logits), terminated) over (H, B), unweighted as [T]'s episodic mode."""
    return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, terminated))
