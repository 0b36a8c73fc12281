"""Scoped float64 in JAX, on every supported JAX version.

The float64 layers (the JAX ODE, the target simulator's JAX backend, the env's fused step,
the system identification) compute inside a context in which JAX uses 64-bit types, and the
setting is restored after it: nothing global changes, so the agents stay float32. JAX
exposes that context as `jax.enable_x64(True)` in its recent versions and as
`jax.experimental.enable_x64()` in 0.5 (the oldest pyproject.toml allows)."""

from __future__ import annotations

import jax


def x64():
    """A context manager in which JAX computes in float64 (scoped, restored on exit)."""
    scoped = getattr(jax, "enable_x64", None)
    if scoped is not None:
        return scoped(True)
    from jax.experimental import enable_x64

    return enable_x64(True)
