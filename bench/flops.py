"""Arithmetic of a jitted call and the rate this machine reaches on dense layers (issue 18).

Whether a learning loop can be made faster by engineering, or only by doing less
arithmetic, is a measurement: XLA's own count of a compiled call's floating-point operations
(`cost_analysis()["flops"]`: a multiply-add counts 2, an elementwise op 1, a transcendental
its own count), divided by its time, against the rate the same process reaches on a chain
of dense layers of the model's width (`matmul_rate`), timed in the same run so that both see
the same load. A call near the dense rate is bound by its arithmetic: only less of it
(smaller batches, narrower nets, fewer updates) makes it faster.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp


def compiled_flops(jitted, *args, **kwargs) -> float:
    """XLA's count of floating-point operations of one call of `jitted` (a `jax.jit`
    function) on these arguments; ValueError if the backend reports none."""
    analysis = jitted.lower(*args, **kwargs).compile().cost_analysis()
    if isinstance(analysis, list):  # older jax: one dict per device program
        analysis = analysis[0]
    flops = float((analysis or {}).get("flops", 0.0))
    if flops <= 0:
        raise ValueError(f"the backend reports no flop count for {jitted}")
    return flops


def matmul_rate(rows: int, width: int, seconds: float = 0.5) -> float:
    """FLOP/s of two dense float32 layers (rows x width) @ (width x width) with a tanh
    between them, jitted, timed for about `seconds` after a warm-up: the rate a network
    of this width can reach here."""
    x = jnp.ones((rows, width), jnp.float32)
    w = jnp.full((width, width), 1.0 / width, jnp.float32)
    layers = jax.jit(lambda x, w: jnp.tanh(x @ w) @ w)
    jax.block_until_ready(layers(x, w))
    flops = 4.0 * rows * width * width
    calls, t0 = 0, time.perf_counter()
    while True:
        out = layers(x, w)
        calls += 1
        if calls % 16 == 0:
            jax.block_until_ready(out)
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds:
                return calls * flops / elapsed
