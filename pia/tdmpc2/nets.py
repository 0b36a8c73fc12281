"""Plain-JAX layers as pytrees of arrays: Linear, LayerNorm, NormedLinear MLPs, ensembles.

A layer is a dict of arrays; an MLP is a list of layers. Structure decides behaviour at trace
time (a last layer with `ln_scale` is Linear -> LayerNorm -> activation), so the parameters
carry no Python flags and save to npz as they are. Source: [T] `common/layers.py`, `init.py`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from pia.tdmpc2.math import mish

Layer = dict[str, jax.Array]
MLP = list[Layer]

INIT_STD = 0.02
"""[T] init.weight_init: truncated-normal weights with std 0.02, zero biases."""
LN_EPS = 1e-5
"""torch.nn.LayerNorm default ([J] uses flax's 1e-6)."""


def init_linear(key: jax.Array, in_dim: int, out_dim: int, norm: bool) -> Layer:
    """Weights (in_dim, out_dim) ~ 0.02 * truncated N(0, 1) at +-2 std; biases 0."""
    w = INIT_STD * jax.random.truncated_normal(key, -2.0, 2.0, (in_dim, out_dim), jnp.float32)
    layer = {"w": w, "b": jnp.zeros((out_dim,), jnp.float32)}
    if norm:
        layer["ln_scale"] = jnp.ones((out_dim,), jnp.float32)
        layer["ln_bias"] = jnp.zeros((out_dim,), jnp.float32)
    return layer


def layer_norm(layer: Layer, x: jax.Array) -> jax.Array:
    mean = jnp.mean(x, axis=-1, keepdims=True)
    var = jnp.mean((x - mean) ** 2, axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + LN_EPS) * layer["ln_scale"] + layer["ln_bias"]


def init_mlp(
    key: jax.Array,
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    out_norm: bool = False,
    zero_out: bool = False,
) -> MLP:
    """NormedLinear hidden layers, then a Linear (with LayerNorm if `out_norm`).

    `zero_out` zeroes the last weights so two-hot heads start decoding exactly 0 ([T] init).
    """
    dims = [in_dim, *hidden, out_dim]
    keys = jax.random.split(key, len(dims) - 1)
    layers = [init_linear(keys[i], dims[i], dims[i + 1], norm=True) for i in range(len(hidden))]
    last = init_linear(keys[-1], dims[-2], dims[-1], norm=out_norm)
    if zero_out:
        last["w"] = jnp.zeros_like(last["w"])
    return [*layers, last]


def dropout_masks(key: jax.Array, members: int, shape: tuple[int, ...], rate: float) -> jax.Array:
    """(members, *shape) bool keep masks of inverted dropout, keep probability 1 - rate, one
    key per ensemble member (`jax.random.split(key, members)`). Training draws them once per
    update (pia.tdmpc2.update_noise), so a port can be given them as arrays."""
    keys = jax.random.split(key, members)
    return jax.vmap(lambda k: jax.random.bernoulli(k, 1.0 - rate, shape))(keys)


def dropout(x: jax.Array, keep: jax.Array | None, rate: float) -> jax.Array:
    """Inverted dropout with the keep mask given: where(keep, x / (1 - rate), 0); identity when
    `keep` is None (evaluation) or rate is 0."""
    if keep is None or rate == 0.0:
        return x
    return jnp.where(keep, x / (1.0 - rate), 0.0)


def mlp(
    layers: MLP,
    x: jax.Array,
    out_act: Callable[[jax.Array], jax.Array] | None = None,
    dropout_rate: float = 0.0,
    keep: jax.Array | None = None,
) -> jax.Array:
    """Apply an MLP over the last axis of x (..., in) -> (..., out).

    Hidden layers are Linear -> [Dropout, first layer only] -> LayerNorm -> Mish ([T] order);
    `keep` (..., hidden) is the dropout's keep mask (None: no dropout).
    """
    for i, layer in enumerate(layers[:-1]):
        x = x @ layer["w"] + layer["b"]
        if i == 0:
            x = dropout(x, keep, dropout_rate)
        x = mish(layer_norm(layer, x))
    last = layers[-1]
    x = x @ last["w"] + last["b"]
    if "ln_scale" in last:
        x = layer_norm(last, x)
    return out_act(x) if out_act is not None else x


def init_ensemble(key: jax.Array, size: int, init: Callable[[jax.Array], MLP]) -> MLP:
    """`size` independent MLPs stacked along a leading axis of every array."""
    return jax.vmap(init)(jax.random.split(key, size))


def ensemble(
    layers: MLP, x: jax.Array, dropout_rate: float = 0.0, keep: jax.Array | None = None
) -> jax.Array:
    """Apply a stacked ensemble to the same input: (..., in) -> (K, ..., out).

    `keep` (K, ..., hidden): each member's dropout mask (`dropout_masks`); None: no dropout.
    """
    if keep is None:
        return jax.vmap(lambda p: mlp(p, x))(layers)
    return jax.vmap(lambda p, k: mlp(p, x, dropout_rate=dropout_rate, keep=k))(layers, keep)


def num_params(tree) -> int:
    """Total number of scalars in a pytree."""
    return sum(int(a.size) for a in jax.tree_util.tree_leaves(tree))
