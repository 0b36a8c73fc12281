"""Matrix-product arithmetic of a call and the rate this machine reaches on dense layers
(issue 18: is a learning loop bound by its arithmetic, or by something engineering removes?).

`matmul_flops` counts the floating-point operations of every matrix product (`dot_general`,
2 per multiply-add) in the call's jaxpr, backward passes included, with each `scan` body
counted `length` times and a `cond` by its costliest branch. (XLA's own
`cost_analysis()["flops"]` counts a loop body once whatever its trip count, so it
understates MPPI's iterations and a TD-MPC2 update's latent rollout; it also counts
elementwise work, which these figures leave out on purpose.) `matmul_rate` times two dense
float32 layers of a given width in the same process, so a call's matmul FLOP / its time,
over that rate, is the share of the call's time that its matrix products would take at
this machine's dense speed: near 1, the call is bound by its arithmetic, and only less of
it (smaller batches, narrower nets, fewer updates) makes it faster.
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
from jax.extend import core as jcore


def _dot_flops(eqn) -> float:
    (contract, _), _ = eqn.params["dimension_numbers"]
    lhs = eqn.invars[0].aval.shape
    out = eqn.outvars[0].aval.shape
    return 2.0 * math.prod(out) * math.prod(lhs[d] for d in contract)


def _sub_jaxprs(value):
    """The jaxprs held by one equation parameter (a jaxpr, a closed jaxpr, or a tuple)."""
    if isinstance(value, jcore.ClosedJaxpr):
        return [value.jaxpr]
    if isinstance(value, jcore.Jaxpr):
        return [value]
    if isinstance(value, tuple | list):
        return [j for v in value for j in _sub_jaxprs(v)]
    return []


def _jaxpr_flops(jaxpr, loops: list) -> float:
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            total += _dot_flops(eqn)
            continue
        if name == "cond":
            total += max(_jaxpr_flops(j, loops) for j in _sub_jaxprs(eqn.params["branches"]))
            continue
        inner = sum(_jaxpr_flops(j, loops) for v in eqn.params.values() for j in _sub_jaxprs(v))
        if name == "scan":
            inner *= eqn.params["length"]
        elif name == "while" and inner:
            loops.append(inner)  # trip count unknown before running: counted once
        total += inner
    return total


def matmul_flops(fn, *args) -> float:
    """FLOPs of the matrix products of one call fn(*args) (statics closed over in `fn`);
    ValueError if it has none, or if a `while` loop with matrix products leaves the count
    open (its trip count is known only at run time)."""
    loops: list[float] = []
    flops = _jaxpr_flops(jax.make_jaxpr(fn)(*args).jaxpr, loops)
    if loops:
        raise ValueError(f"{len(loops)} while loop(s) with matrix products: the count is open")
    if flops <= 0:
        raise ValueError("the call has no matrix products")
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
