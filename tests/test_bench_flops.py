"""bench/flops.py: the matrix-product FLOPs of a call (loops counted by their trip count) and
the dense-layer rate they are compared with (issue 18's "arithmetic-bound or not" figures)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest
from bench_scripts import load_bench


def test_a_matmul_is_two_flops_per_multiply_add_batched_or_not():
    count = load_bench("flops").matmul_flops
    assert count(jnp.matmul, jnp.ones((8, 16)), jnp.ones((16, 4))) == 2 * 8 * 16 * 4
    assert count(jnp.matmul, jnp.ones((3, 8, 16)), jnp.ones((3, 16, 4))) == 3 * 2 * 8 * 16 * 4


def test_a_scan_body_counts_once_per_step_and_jit_and_grad_are_seen_through():
    count = load_bench("flops").matmul_flops

    def rollout(x, w):
        return jax.lax.scan(lambda c, _: (jnp.tanh(c @ w), None), x, None, length=6)[0].sum()

    x, w = jnp.ones((4, 8)), jnp.ones((8, 8))
    one_step = 2 * 4 * 8 * 8
    assert count(jax.jit(rollout), x, w) == 6 * one_step
    # backward: each step's product again for the cotangent of c and of w
    assert count(jax.grad(rollout, argnums=(0, 1)), x, w) == 3 * 6 * one_step


def test_a_cond_counts_its_costliest_branch():
    def f(p, x):
        return jax.lax.cond(p, lambda x: x @ x @ x, lambda x: x @ x, x)

    assert load_bench("flops").matmul_flops(f, True, jnp.ones((4, 4))) == 2 * 2 * 4 * 4 * 4


def test_a_while_loop_with_products_and_a_call_without_any_are_refused():
    flops = load_bench("flops")

    def loop(x):
        return jax.lax.while_loop(lambda c: c[0, 0] < 10, lambda c: c @ c, x)

    with pytest.raises(ValueError, match="while loop"):
        flops.matmul_flops(loop, jnp.ones((2, 2)))
    with pytest.raises(ValueError, match="no matrix products"):
        flops.matmul_flops(jnp.tanh, jnp.ones(3))


def test_matmul_rate_is_a_positive_rate_in_flop_per_second():
    rate = load_bench("flops").matmul_rate(rows=16, width=32, seconds=0.05)
    assert 1e6 < rate < 1e14  # any CPU or GPU: between a MFLOP/s and 100 TFLOP/s
