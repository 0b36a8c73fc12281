"""pia.dynamics.fast_trig against NumPy's libm: value, special values and gradient."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.dynamics import fast_trig
from pia.jax_x64 import x64

ULP = np.finfo(np.float64).eps  # 2^-52


def _points(scale: float) -> np.ndarray:
    rng = np.random.default_rng(int(scale * 1000) % 2**32)
    x = rng.normal(size=20_000) * scale
    return np.concatenate([x, -x, [0.0, -0.0, np.pi / 4, np.pi / 2, np.pi, 1.0, -1.0]])


@pytest.mark.parametrize("scale", [1e-3, 0.3, 1.0, 3.0, 30.0, 1e3, 1e6])
def test_sin_cos_within_4_ulp_absolute_of_libm(scale):
    x = _points(scale)
    with x64():
        s, c = (np.asarray(v) for v in jax.jit(fast_trig.sin_cos)(x))
        s_only = np.asarray(jax.jit(fast_trig.sin)(x))
    assert s.dtype == np.float64
    assert np.max(np.abs(s - np.sin(x))) <= 4 * ULP
    assert np.max(np.abs(c - np.cos(x))) <= 4 * ULP
    np.testing.assert_array_equal(s_only, s)


@pytest.mark.parametrize("scale", [1e-3, 0.3, 1.0, 3.0, 30.0, 1e3, 1e6])
def test_arctan_within_4_ulp_relative_of_libm(scale):
    x = _points(scale)
    with x64():
        a = np.asarray(jax.jit(fast_trig.arctan)(x))
    ref = np.arctan(x)
    rel = np.abs(a - ref) / np.maximum(np.abs(ref), np.finfo(float).tiny)
    assert np.max(rel) <= 4 * ULP
    assert np.all(np.sign(a) == np.sign(ref))  # odd, and 0 at 0


def test_special_values():
    x = np.array([np.nan, np.inf, -np.inf, 0.0])
    with x64():
        s, c = (np.asarray(v) for v in fast_trig.sin_cos(jnp.asarray(x)))
        a = np.asarray(fast_trig.arctan(jnp.asarray(x)))
    assert np.isnan(s[:3]).all() and np.isnan(c[:3]).all()  # as libm: sin(inf) is NaN
    assert (s[3], c[3]) == (0.0, 1.0)
    assert np.isnan(a[0]) and a[3] == 0.0
    np.testing.assert_allclose(a[1:3], [np.pi / 2, -np.pi / 2], rtol=0, atol=ULP)


def test_gradients_are_the_derivatives_including_at_zero():
    x = np.array([0.0, 1e-8, 0.3, -0.41, 0.42, 0.99, 1.0, 1.01, -2.5, 40.0, 7.0, -13.0])
    with x64():
        ds = np.asarray(jax.vmap(jax.grad(fast_trig.sin))(jnp.asarray(x)))
        dc = np.asarray(jax.vmap(jax.grad(lambda v: fast_trig.sin_cos(v)[1]))(jnp.asarray(x)))
        da = np.asarray(jax.vmap(jax.grad(fast_trig.arctan))(jnp.asarray(x)))
    np.testing.assert_allclose(ds, np.cos(x), rtol=0, atol=8 * ULP)
    np.testing.assert_allclose(dc, -np.sin(x), rtol=0, atol=8 * ULP)
    np.testing.assert_allclose(da, 1.0 / (1.0 + x * x), rtol=16 * ULP, atol=0)
