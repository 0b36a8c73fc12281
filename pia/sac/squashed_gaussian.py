"""The tanh-squashed diagonal Gaussian policy distribution (Haarnoja et al. 2018, App. C).

u = mu + sigma * eps, eps ~ N(0, I) (reparameterised), a = tanh(u) in (-1, 1)^A, and by the
change of variables log pi(a|s) = sum_i [log N(u_i; mu_i, sigma_i) - log(1 - tanh(u_i)^2)].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_LOG_SQRT_2PI = 0.5 * jnp.log(2.0 * jnp.pi)


def gaussian_log_prob(u: jax.Array, mu: jax.Array, log_std: jax.Array) -> jax.Array:
    """Elementwise log N(u; mu, exp(log_std)^2). All (B, A)."""
    z = (u - mu) * jnp.exp(-log_std)
    return -0.5 * z**2 - log_std - _LOG_SQRT_2PI


def tanh_log_det(u: jax.Array, eps: float) -> jax.Array:
    """log |d tanh(u) / du| elementwise, (B, A).

    eps > 0: log(1 - tanh(u)^2 + eps), discor.pytorch's form (biased by eps, bounded below).
    eps = 0: the exact identity log(1 - tanh^2 u) = 2 (log 2 - u - softplus(-2u)), stable for
    large |u| where 1 - tanh^2 underflows.
    """
    if eps > 0.0:
        return jnp.log(1.0 - jnp.tanh(u) ** 2 + eps)
    return 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def sample(
    key: jax.Array, mu: jax.Array, log_std: jax.Array, eps: float
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample. mu, log_std (B, A) -> action (B, A), log_prob (B,); the
    N(0, I) noise is drawn from `key` (`sample_with_noise` takes it as an array)."""
    return sample_with_noise(jax.random.normal(key, mu.shape, mu.dtype), mu, log_std, eps)


def sample_with_noise(
    noise: jax.Array, mu: jax.Array, log_std: jax.Array, eps: float
) -> tuple[jax.Array, jax.Array]:
    """`sample` with its standard-normal noise (B, A) given: u = mu + sigma * noise,
    a = tanh(u); returns action (B, A), log_prob (B,) (a port needs no PRNG)."""
    u = mu + jnp.exp(log_std) * noise
    log_prob = jnp.sum(gaussian_log_prob(u, mu, log_std) - tanh_log_det(u, eps), axis=-1)
    return jnp.tanh(u), log_prob


def log_prob(
    action: jax.Array, mu: jax.Array, log_std: jax.Array, eps: float, clip: float = 1.0 - 1e-6
) -> jax.Array:
    """log pi(action) for a given squashed action (B, A) -> (B,); inverts tanh (clipped)."""
    u = jnp.arctanh(jnp.clip(action, -clip, clip))
    return jnp.sum(gaussian_log_prob(u, mu, log_std) - tanh_log_det(u, eps), axis=-1)


def deterministic_action(mu: jax.Array) -> jax.Array:
    """The evaluation action tanh(mu) (discor.pytorch; the squashed mean, not the exact mode)."""
    return jnp.tanh(mu)
