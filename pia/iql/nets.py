"""IQL networks as pytrees of arrays: ReLU MLPs for V(s), the twin critic Q(s, a) and the
Gaussian actor with a state-independent log-std (official `value_net.py`, `policy.py`).

Every Dense kernel is orthogonal with gain sqrt(2), biases zero (official `common.py`
`default_init`), the output layers included. A layer is {"w": (in, out), "b": (out,)}.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

MLP = list[dict[str, jax.Array]]

INIT_GAIN = 2.0**0.5
"""Orthogonal-init gain of every kernel (official `default_init`)."""


def init_mlp(key: jax.Array, sizes: tuple[int, ...], gain: float = INIT_GAIN) -> MLP:
    """Orthogonal (gain) kernels (sizes[i], sizes[i+1]) and zero biases."""
    init = jax.nn.initializers.orthogonal(gain)
    keys = jax.random.split(key, len(sizes) - 1)
    return [
        {"w": init(k, (n_in, n_out), jnp.float32), "b": jnp.zeros((n_out,), jnp.float32)}
        for k, n_in, n_out in zip(keys, sizes[:-1], sizes[1:], strict=True)
    ]


def mlp(layers: MLP, x: jax.Array) -> jax.Array:
    """(..., in) -> (..., out): ReLU after every layer but the last."""
    for layer in layers[:-1]:
        x = jax.nn.relu(x @ layer["w"] + layer["b"])
    return x @ layers[-1]["w"] + layers[-1]["b"]


def init_value(key: jax.Array, obs_dim: int, hidden: tuple[int, ...]) -> MLP:
    """V: s -> hidden -> 1."""
    return init_mlp(key, (obs_dim, *hidden, 1))


def value(params: MLP, obs: jax.Array) -> jax.Array:
    """V(s): (..., O) -> (...,)."""
    return mlp(params, obs)[..., 0]


def init_critic(key: jax.Array, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> MLP:
    """Two independent Q MLPs concat(s, a) -> hidden -> 1, stacked on a leading (2,) axis."""
    return jax.vmap(lambda k: init_mlp(k, (obs_dim + act_dim, *hidden, 1)))(
        jax.random.split(key, 2)
    )


def critic(params: MLP, obs: jax.Array, action: jax.Array) -> jax.Array:
    """(Q1, Q2)(s, a): (..., O), (..., A) -> (2, ...)."""
    x = jnp.concatenate([obs, action], axis=-1)
    return jax.vmap(lambda p: mlp(p, x)[..., 0])(params)


def init_actor(key: jax.Array, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> dict:
    """{"mlp": s -> hidden -> A (the pre-tanh mean), "log_std": (A,) zeros}."""
    return {
        "mlp": init_mlp(key, (obs_dim, *hidden, act_dim)),
        "log_std": jnp.zeros((act_dim,), jnp.float32),
    }


def actor(
    params: dict, obs: jax.Array, log_std_min: float, log_std_max: float
) -> tuple[jax.Array, jax.Array]:
    """Policy N(tanh(mlp(s)), diag sigma^2), not tanh-squashed (official
    `tanh_squash_distribution=False`). Returns mean (..., A) in (-1, 1) and log_std (A,)
    clipped to [log_std_min, log_std_max]."""
    mean = jnp.tanh(mlp(params["mlp"], obs))
    return mean, jnp.clip(params["log_std"], log_std_min, log_std_max)


def num_params(tree) -> int:
    return sum(int(a.size) for a in jax.tree_util.tree_leaves(tree))
