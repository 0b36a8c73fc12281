"""Pure helpers of TD-MPC2: symlog, two-hot regression, SimNorm, the squashed Gaussian.

Functions take arrays and scalars, never the config (STYLE.md #4). Sources: [T]
`tdmpc2/common/math.py`, `common/layers.py`; reference/tdmpc2.md, section "Discrete regression".
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def symlog(x: jax.Array) -> jax.Array:
    """sign(x) * log(1 + |x|): compresses large rewards and values ([T] math.symlog)."""
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x: jax.Array) -> jax.Array:
    """Inverse of `symlog`: sign(x) * (exp|x| - 1)."""
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


def bin_centres(vmin: float, vmax: float, num_bins: int) -> jax.Array:
    """(num_bins,) equally spaced centres in symlog space."""
    return jnp.linspace(vmin, vmax, num_bins)


def two_hot(x: jax.Array, vmin: float, vmax: float, num_bins: int) -> jax.Array:
    """Encode scalars as two-hot vectors over bins in symlog space.

    Args:
        x: (...,) scalars (reward or value units).
    Returns:
        (..., num_bins) weights summing to one: bin k gets 1 - delta, bin k + 1 gets delta,
        with y = clip(symlog x) = vmin + (k + delta) * bin_size.
    """
    bin_size = (vmax - vmin) / (num_bins - 1)
    y = jnp.clip(symlog(x), vmin, vmax)
    pos = (y - vmin) / bin_size  # (...,) fractional bin index in [0, num_bins - 1]
    k = jnp.clip(jnp.floor(pos), 0, num_bins - 2).astype(jnp.int32)
    delta = pos - k  # in [0, 1]; equals 1 only at y = vmax, where bin k + 1 is the last bin
    lower = jax.nn.one_hot(k, num_bins, dtype=x.dtype) * (1.0 - delta)[..., None]
    upper = jax.nn.one_hot(k + 1, num_bins, dtype=x.dtype) * delta[..., None]
    return lower + upper


def two_hot_inv(logits: jax.Array, vmin: float, vmax: float) -> jax.Array:
    """Decode (..., num_bins) logits to (...,) scalars: symexp(sum softmax(logits) * centres)."""
    centres = bin_centres(vmin, vmax, logits.shape[-1])
    return symexp(jnp.sum(jax.nn.softmax(logits, axis=-1) * centres, axis=-1))


def soft_ce(logits: jax.Array, target: jax.Array, vmin: float, vmax: float) -> jax.Array:
    """Cross-entropy between (..., num_bins) logits and the two-hot code of (...,) targets."""
    code = two_hot(target, vmin, vmax, logits.shape[-1])
    return -jnp.sum(code * jax.nn.log_softmax(logits, axis=-1), axis=-1)


def simnorm(x: jax.Array, group_dim: int) -> jax.Array:
    """SimNorm: softmax within consecutive groups of `group_dim` of the last axis (tau = 1)."""
    shape = x.shape
    groups = x.reshape(*shape[:-1], shape[-1] // group_dim, group_dim)
    return jax.nn.softmax(groups, axis=-1).reshape(shape)


MISH_EXP_CAP = 20.0
"""exp(x) is capped here: above it tanh(softplus(x)) is 1 in float32 (1 - 8e-18 at 20), so
mish(x) = x and its derivative 1 come out exactly and nothing overflows."""


def _tanh_softplus(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(tanh(softplus(x)), e = exp(min(x, cap))) with one exponential, by the identity
    tanh(log(1 + e)) = ((1 + e)^2 - 1) / ((1 + e)^2 + 1) = n / (n + 2), n = e (e + 2)."""
    e = jnp.exp(jnp.minimum(x, MISH_EXP_CAP))
    n = e * (e + 2.0)
    return n / (n + 2.0), e


@jax.custom_jvp
def mish(x: jax.Array) -> jax.Array:
    """Mish activation x tanh(softplus(x)) (Table 18: LayerNorm + Mish).

    One exponential (`_tanh_softplus`) instead of `jnp.tanh(jax.nn.softplus(x))`, whose
    softplus (a logaddexp) and tanh cost ~5x more CPU time than the rest of a layer's
    elementwise work; the same function within 4e-7 relative of the float64 definition, as
    the direct form (tests/test_tdmpc2_math.py). The derivative is given in closed form,
    tanh(sp) + x (1 - tanh(sp)^2) sigmoid(x), from the same exponential: left to autodiff,
    a select-based form made a `cpu`-preset update 1.6x slower (benchmarks.md).
    """
    return x * _tanh_softplus(x)[0]


@mish.defjvp
def _mish_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    t, e = _tanh_softplus(x)
    return x * t, (t + x * (1.0 - t * t) * (e / (1.0 + e))) * dx


def squash_log_std(raw: jax.Array, log_std_min: float, log_std_max: float) -> jax.Array:
    """Map the raw policy output to [log_std_min, log_std_max] smoothly ([T] math.log_std)."""
    return log_std_min + 0.5 * (log_std_max - log_std_min) * (jnp.tanh(raw) + 1.0)


def gaussian_logprob(eps: jax.Array, log_std: jax.Array) -> jax.Array:
    """(...,) log-density of mean + std * eps under N(mean, std), summed over the last axis."""
    residual = -0.5 * eps**2 - log_std
    return jnp.sum(residual, axis=-1) - 0.5 * math.log(2.0 * math.pi) * eps.shape[-1]


def tanh_log_det(action: jax.Array) -> jax.Array:
    """(...,) log|d tanh(u)/du| summed over the last axis, at action = tanh(u) ([T] squash)."""
    return jnp.sum(jnp.log(jax.nn.relu(1.0 - action**2) + 1e-6), axis=-1)
