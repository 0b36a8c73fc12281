"""bench/flops.py: XLA's flop count of a compiled call, and the dense-layer rate it is
compared with (issue 18's "arithmetic-bound or not" figures)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("flops", ROOT / "bench" / "flops.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_flop_count_of_a_matmul_is_two_multiply_adds_per_product_term():
    flops = _module().compiled_flops(jax.jit(jnp.matmul), jnp.ones((8, 16)), jnp.ones((16, 4)))
    assert flops == 2 * 8 * 16 * 4


def test_flop_count_passes_static_arguments_and_grows_with_the_work():
    f = jax.jit(lambda x, n: jnp.linalg.matrix_power(x, n), static_argnames="n")
    x = jnp.ones((32, 32))
    counts = [_module().compiled_flops(f, x, n=n) for n in (2, 4)]
    assert 0 < counts[0] < counts[1]


def test_a_call_without_arithmetic_is_refused():
    with pytest.raises(ValueError, match="no flop count"):
        _module().compiled_flops(jax.jit(lambda x: x), jnp.ones(3))


def test_matmul_rate_is_a_positive_rate_in_flop_per_second():
    rate = _module().matmul_rate(rows=16, width=32, seconds=0.05)
    assert 1e6 < rate < 1e14  # any CPU or GPU: between a MFLOP/s and 100 TFLOP/s
