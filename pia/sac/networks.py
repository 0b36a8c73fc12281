"""Plain-JAX MLPs as pytrees: the SAC policy (s -> mu, log sigma) and an ensemble of Q
functions (concat(s, a) -> Q) with stacked parameters, evaluated with `vmap`.

discor.pytorch `network.py` (baselines.md section 1): ReLU hidden layers, linear output,
Xavier-uniform weights (gain 1), zero biases.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

MLPParams = list[dict[str, jax.Array]]
"""One {"w": (in, out), "b": (out,)} dict per layer."""


def mlp_init(key: jax.Array, sizes: tuple[int, ...]) -> MLPParams:
    """Xavier-uniform weights, U(-l, l) with l = sqrt(6 / (fan_in + fan_out)); zero biases."""
    keys = jax.random.split(key, len(sizes) - 1)
    layers = []
    for k, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:], strict=True):
        limit = jnp.sqrt(6.0 / (fan_in + fan_out))
        w = jax.random.uniform(k, (fan_in, fan_out), jnp.float32, -limit, limit)
        layers.append({"w": w, "b": jnp.zeros((fan_out,), jnp.float32)})
    return layers


def mlp_apply(params: MLPParams, x: jax.Array) -> jax.Array:
    """ReLU after every layer but the last. x: (..., in) -> (..., out)."""
    for layer in params[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def policy_init(key: jax.Array, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> MLPParams:
    """Policy MLP s -> 2|A| (mu and log sigma halves)."""
    return mlp_init(key, (obs_dim, *hidden, 2 * act_dim))


def policy_apply(
    params: MLPParams, obs: jax.Array, log_std_min: float, log_std_max: float
) -> tuple[jax.Array, jax.Array]:
    """obs (B, O) -> mu (B, A), log_std (B, A) clamped to [log_std_min, log_std_max]."""
    out = mlp_apply(params, obs)  # (B, 2A)
    mu, log_std = jnp.split(out, 2, axis=-1)
    return mu, jnp.clip(log_std, log_std_min, log_std_max)


def q_init(
    key: jax.Array, obs_dim: int, act_dim: int, hidden: tuple[int, ...], num_q: int
) -> MLPParams:
    """`num_q` independent Q MLPs, parameters stacked on a leading (num_q,) axis."""
    keys = jax.random.split(key, num_q)
    return jax.vmap(lambda k: mlp_init(k, (obs_dim + act_dim, *hidden, 1)))(keys)


def q_apply(params: MLPParams, obs: jax.Array, action: jax.Array) -> jax.Array:
    """obs (B, O), action (B, A) -> Q (num_q, B), one row per Q function."""
    x = jnp.concatenate([obs, action], axis=-1)  # (B, O + A)
    return jax.vmap(lambda p: mlp_apply(p, x)[..., 0])(params)
