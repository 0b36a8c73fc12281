"""Pure helpers and losses of pia.tdmpc2 on hand-made cases (no jit compile of the agent)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pia.tdmpc2 import losses
from pia.tdmpc2.config import TDMPC2Config, preset
from pia.tdmpc2.math import (
    gaussian_logprob,
    mish,
    simnorm,
    soft_ce,
    squash_log_std,
    symexp,
    symlog,
    two_hot,
    two_hot_inv,
)

VMIN, VMAX, BINS = -10.0, 10.0, 101


def test_symlog_symexp_round_trip():
    x = jnp.array([-1e4, -3.5, -1e-3, 0.0, 2e-3, 1.0, 250.0])
    np.testing.assert_allclose(symexp(symlog(x)), x, rtol=1e-5, atol=1e-6)
    assert float(symlog(jnp.float32(math.e - 1))) == pytest.approx(1.0)


def _mish_f64(x: np.ndarray) -> np.ndarray:
    """The definition x tanh(softplus(x)) in float64 (softplus stable for large x)."""
    return x * np.tanh(np.logaddexp(0.0, x))


def test_mish_is_x_tanh_softplus_x_to_float32_precision():
    x = np.concatenate([np.linspace(-40, 40, 200_001), [-1e4, -88.0, 19.99, 20.0, 20.01, 1e4]])
    got = np.asarray(mish(jnp.asarray(x, jnp.float32)), np.float64)
    ref = _mish_f64(x.astype(np.float32).astype(np.float64))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=4e-7, atol=1e-30)  # XLA flushes denormals
    direct = np.asarray(jnp.asarray(x, jnp.float32) * jnp.tanh(jax.nn.softplus(x)), np.float64)
    assert np.abs(got - ref).max() <= 1.5 * np.abs(direct - ref).max()  # no worse than before


def test_mish_gradient_is_the_definition_s_and_finite_everywhere():
    x = np.concatenate([np.linspace(-30, 30, 6001), [-1e4, 20.0, 1e4]]).astype(np.float32)
    grad = np.asarray(jax.vmap(jax.grad(mish))(jnp.asarray(x)), np.float64)
    assert np.all(np.isfinite(grad))
    x64 = x.astype(np.float64)
    sp = np.logaddexp(0.0, x64)
    ref = np.tanh(sp) + x64 * (1 - np.tanh(sp) ** 2) / (1 + np.exp(-x64))  # d/dx x tanh(sp)
    np.testing.assert_allclose(grad, ref, rtol=1e-5, atol=2e-6)


def test_two_hot_round_trip_and_weights():
    x = jnp.array([-500.0, -7.3, -0.05, 0.0, 0.31, 12.0, 2000.0])
    code = two_hot(x, VMIN, VMAX, BINS)  # (7, 101)
    np.testing.assert_allclose(code.sum(-1), 1.0, atol=1e-6)
    assert int((code > 0).sum(-1).max()) <= 2
    # log(code) as logits: softmax returns the code, whose expectation is symlog(x) exactly.
    decoded = two_hot_inv(jnp.log(code + 1e-30), VMIN, VMAX)
    np.testing.assert_allclose(decoded, x, rtol=1e-4, atol=1e-6)


def test_two_hot_clips_outside_the_support():
    code = two_hot(jnp.array([1e9, -1e9]), VMIN, VMAX, BINS)
    assert float(code[0, -1]) == pytest.approx(1.0)
    assert float(code[1, 0]) == pytest.approx(1.0)


def test_two_hot_puts_weight_on_the_two_neighbour_bins():
    # symlog(x) = 0.05: halfway between centres 0.0 (bin 50) and 0.2 (bin 51), 0.25 of the way.
    x = symexp(jnp.float32(0.05))
    code = np.asarray(two_hot(x, VMIN, VMAX, BINS))
    np.testing.assert_allclose(code[50], 0.75, atol=1e-5)
    np.testing.assert_allclose(code[51], 0.25, atol=1e-5)


def test_soft_ce_of_uniform_logits_is_log_bins():
    ce = soft_ce(jnp.zeros((3, BINS)), jnp.array([-2.0, 0.0, 5.0]), VMIN, VMAX)
    np.testing.assert_allclose(ce, math.log(BINS), rtol=1e-6)


def test_simnorm_groups_sum_to_one():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(4, 3, 32)) * 5)
    y = simnorm(x, 8).reshape(4, 3, 4, 8)
    np.testing.assert_allclose(y.sum(-1), 1.0, atol=1e-6)
    assert float(y.min()) >= 0.0


def test_log_std_squash_bounds_and_gaussian_logprob():
    s = squash_log_std(jnp.array([-100.0, 0.0, 100.0]), -10.0, 2.0)
    np.testing.assert_allclose(s, [-10.0, -4.0, 2.0], atol=1e-5)
    # N(0, 1) in 2-D at eps = (1, 0): -0.5 - log(2 pi)
    lp = gaussian_logprob(jnp.array([1.0, 0.0]), jnp.zeros(2))
    assert float(lp) == pytest.approx(-0.5 - math.log(2 * math.pi), rel=1e-6)


def test_consistency_loss_hand_case():
    z_pred = jnp.array([[[1.0, 0.0]], [[0.0, 2.0]]])  # (H=2, B=1, L=2)
    z_target = jnp.zeros_like(z_pred)
    # MSE per step: 0.5, 2.0; weights 1, 0.5; divided by H = 2.
    assert float(losses.consistency_loss(z_pred, z_target, 0.5)) == pytest.approx(0.75)


def test_reward_and_value_loss_hand_case():
    H, B, K = 3, 2, 4
    uniform = losses.reward_loss(jnp.zeros((H, B, BINS)), jnp.ones((H, B)), 0.5, VMIN, VMAX)
    assert float(uniform) == pytest.approx(math.log(BINS) * (1 + 0.5 + 0.25) / 3, rel=1e-6)
    target = jnp.zeros((H, B))  # exactly the centre of bin 50
    peaked = jnp.full((K, H, B, BINS), -1e4).at[..., 50].set(0.0)
    assert float(losses.value_loss(peaked, target, 0.5, VMIN, VMAX)) == pytest.approx(0.0)
    wrong = jnp.full((K, H, B, BINS), -1e4).at[..., 60].set(0.0)
    assert float(losses.value_loss(wrong, target, 0.5, VMIN, VMAX)) > 100.0


def test_td_target_and_termination():
    y = losses.td_target(jnp.array([1.0, 1.0]), jnp.array([0.0, 1.0]), jnp.array([10.0, 10.0]), 0.9)
    np.testing.assert_allclose(y, [10.0, 1.0])


def test_running_scale_uses_p5_p95_and_floor_one():
    q0 = jnp.arange(101.0)  # P5 = 5, P95 = 95 with linear interpolation
    assert float(losses.update_scale(jnp.float32(1.0), q0, 0.01)) == pytest.approx(1.89)
    flat = jnp.zeros(16)  # spread 0 is floored at 1: the scale stays at 1
    assert float(losses.update_scale(jnp.float32(1.0), flat, 0.01)) == pytest.approx(1.0)


def test_policy_loss_hand_case():
    q = jnp.array([[2.0, 4.0], [0.0, 0.0]])  # (H+1 = 2, B = 2)
    ent = jnp.array([[1.0, 1.0], [3.0, 3.0]])
    # t=0: -(0.1*1 + 3/2) = -1.6; t=1: -(0.1*3 + 0) = -0.3, weight 0.5; mean over t
    got = losses.policy_loss(q, ent, jnp.float32(2.0), 0.1, 0.5)
    assert float(got) == pytest.approx((-1.6 - 0.15) / 2)


def test_config_validation_and_presets():
    assert preset("paper") == TDMPC2Config()
    assert preset("paper").task_dim == 3 and preset("paper", task_conditioning="none").task_dim == 0
    with pytest.raises(ValueError, match="uncertainty"):
        TDMPC2Config(uncertainty="bogus")
    with pytest.raises(ValueError, match="simnorm_dim"):
        TDMPC2Config(latent_dim=30)
    with pytest.raises(ValueError, match="unknown"):
        TDMPC2Config.from_dict({**TDMPC2Config().to_dict(), "extra": 1})
    with pytest.raises(ValueError, match="preset"):
        preset("huge")
