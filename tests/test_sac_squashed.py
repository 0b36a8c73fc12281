"""The tanh-squashed Gaussian: log-probabilities against a numerical change of variables."""

import jax
import jax.numpy as jnp
import numpy as np

from pia.sac import squashed_gaussian as sg


def _numerical_log_prob(a, mu, log_std):
    """log p_a(a) = log N(atanh a; mu, sigma) - log |d tanh/du| with a central difference."""
    u = np.arctanh(a)
    h = 1e-6
    dtanh = (np.tanh(u + h) - np.tanh(u - h)) / (2 * h)
    sigma = np.exp(log_std)
    log_n = -0.5 * ((u - mu) / sigma) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
    return np.sum(log_n - np.log(dtanh), axis=-1)


def test_log_prob_of_samples_equals_change_of_variables():
    key = jax.random.PRNGKey(0)
    mu = jnp.array([[0.3, -1.0, 0.0], [1.5, 0.2, -0.4]], jnp.float32)  # (2, 3)
    log_std = jnp.array([[-0.5, 0.0, 0.4], [-1.0, -2.0, 0.1]], jnp.float32)
    for i in range(5):
        action, logp = sg.sample(jax.random.fold_in(key, i), mu, log_std, eps=0.0)
        a = np.asarray(action, np.float64)
        want = _numerical_log_prob(a, np.asarray(mu, np.float64), np.asarray(log_std, np.float64))
        # float32 sample and atanh near |a| -> 1 limit agreement to ~1e-3 nats.
        np.testing.assert_allclose(np.asarray(logp), want, atol=2e-3, rtol=1e-4)
        np.testing.assert_allclose(
            np.asarray(sg.log_prob(action, mu, log_std, eps=0.0)), want, atol=2e-3, rtol=1e-4
        )


def test_log_det_forms_against_float64():
    u = np.linspace(-3.0, 3.0, 61)[:, None]  # |a| <= tanh(3) ~ 0.995
    ref = np.log(1.0 - np.tanh(u) ** 2)  # float64
    x_min = 1.0 - np.tanh(3.0) ** 2  # 9.87e-3
    exact = np.asarray(sg.tanh_log_det(jnp.asarray(u, jnp.float32), 0.0))
    discor = np.asarray(sg.tanh_log_det(jnp.asarray(u, jnp.float32), 1e-6))
    # The stable form keeps float32 precision; the eps form is off by up to eps / x plus the
    # float32 rounding of 1 - tanh^2 (a few 1e-7 absolute), amplified by 1 / x.
    assert np.abs(exact - ref).max() < 1e-5
    assert np.abs(discor - ref).max() < (1e-6 + 5e-7) / x_min
    assert np.all(discor >= ref - 5e-7 / x_min)  # eps only ever raises the log-det


def test_squashed_density_integrates_to_one():
    mu, log_std = np.array([[0.7]]), np.array([[-0.3]])
    a = np.linspace(-1 + 1e-9, 1 - 1e-9, 400_001)[:, None]  # (K, 1)
    logp = np.asarray(
        sg.log_prob(
            jnp.asarray(a, jnp.float32),
            jnp.asarray(mu, jnp.float32),
            jnp.asarray(log_std, jnp.float32),
            eps=0.0,
            clip=1 - 1e-7,
        )
    )
    mass = np.trapezoid(np.exp(logp), a[:, 0])
    assert abs(mass - 1.0) < 2e-3, mass


def test_deterministic_action_is_tanh_mu():
    mu = jnp.array([[-2.0, 0.0, 0.5]])
    np.testing.assert_allclose(np.asarray(sg.deterministic_action(mu)), np.tanh(np.asarray(mu)))
