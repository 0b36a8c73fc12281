"""SAC as pure functions over an explicit state: `init`, `act`, `update`, `update_many`.

Update order and losses follow discor.pytorch `sac.py` (baselines.md section 1): policy step,
then the temperature step with the pre-update log-probabilities, then the Q step whose target
uses the updated policy and temperature, then the Polyak update of the target Q functions.
Batches carry the n-step return and its bootstrap factor, so the update knows nothing of n:

    y = R + discount * [min_j Q'_j(s', a') - alpha log pi(a'|s')],  a' ~ pi(.|s')

with discount = gamma^m (1 - terminated) assembled by `pia.sac.nstep`.

Randomness as arrays (golden/sac/, reference/porting.md): `act_with_noise` and
`update_with_noise` take their N(0, 1) draws as arrays (`UpdateNoise`); `act` and `update`
draw exactly those from their key (`draw_update_noise`) and run the same code on them. `act`
and `update` draw inside their own XLA programs as before (their numbers are unchanged); the
noise-given programs round differently in the last bits, so the two paths agree to float32
rounding (measured <= 1.5e-8 in the weights over 5 steps; tests/test_sac_noise.py holds
1e-6), the next key exactly.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from pia.sac import networks, squashed_gaussian
from pia.sac.config import SACConfig

BATCH_KEYS = ("obs", "action", "reward", "next_obs", "discount")
"""Fields of a training batch: obs (B, O), action (B, A) in [-1, 1], reward (B,) the n-step
discounted return, next_obs (B, O) the state n steps on, discount (B,) the bootstrap factor."""


class UpdateNoise(NamedTuple):
    """Every random number of one update: the reparameterisation noise of its two policy
    samples, N(0, 1) each."""

    pi_eps: jax.Array
    """(B, A) float32: a~ ~ pi(.|s) of the policy loss (and of the temperature loss)."""
    next_eps: jax.Array
    """(B, A) float32: a' ~ pi(.|s') of the Q target (the updated policy)."""


def draw_update_noise(key: jax.Array, batch_size: int, act_dim: int) -> UpdateNoise:
    """The noise `update` draws from the state key `key` (split in 3: the next state key,
    then pi_eps, next_eps)."""
    _, k_pi, k_next = jax.random.split(key, 3)
    shape = (batch_size, act_dim)
    return UpdateNoise(
        jax.random.normal(k_pi, shape, jnp.float32), jax.random.normal(k_next, shape, jnp.float32)
    )


class SACState(NamedTuple):
    """Everything that changes during training; a pytree of arrays (checkpointable)."""

    policy_params: networks.MLPParams
    q_params: networks.MLPParams  # stacked (num_q, ...)
    target_q_params: networks.MLPParams
    log_alpha: jax.Array  # () float32
    policy_opt: optax.OptState
    q_opt: optax.OptState
    alpha_opt: optax.OptState
    key: jax.Array  # (2,) uint32, raw PRNG key
    update_step: jax.Array  # () int32, gradient steps taken


def _optimisers(cfg: SACConfig) -> tuple[optax.GradientTransformation, ...]:
    # Adam with torch's defaults (betas 0.9/0.999, eps 1e-8), no clipping (discor.pytorch).
    return optax.adam(cfg.policy_lr), optax.adam(cfg.q_lr), optax.adam(cfg.alpha_lr)


def init(key: jax.Array, cfg: SACConfig, obs_dim: int, act_dim: int) -> SACState:
    """Fresh networks; the target Q functions start as exact copies (discor.pytorch)."""
    key, k_pi, k_q = jax.random.split(key, 3)
    policy_params = networks.policy_init(k_pi, obs_dim, act_dim, cfg.policy_hidden)
    q_params = networks.q_init(k_q, obs_dim, act_dim, cfg.q_hidden, cfg.num_q)
    log_alpha = jnp.asarray(cfg.init_log_alpha, jnp.float32)
    opt_pi, opt_q, opt_alpha = _optimisers(cfg)
    return SACState(
        policy_params=policy_params,
        q_params=q_params,
        target_q_params=jax.tree_util.tree_map(jnp.copy, q_params),
        log_alpha=log_alpha,
        policy_opt=opt_pi.init(policy_params),
        q_opt=opt_q.init(q_params),
        alpha_opt=opt_alpha.init(log_alpha),
        key=key,
        update_step=jnp.zeros((), jnp.int32),
    )


@partial(jax.jit, static_argnames=("cfg", "deterministic"))
def act(
    policy_params: networks.MLPParams,
    obs: jax.Array,
    key: jax.Array,
    cfg: SACConfig,
    deterministic: bool = False,
) -> jax.Array:
    """obs (N, O) -> action (N, A) in (-1, 1): a sample, or tanh(mu) when deterministic."""
    mu, log_std = networks.policy_apply(policy_params, obs, cfg.log_std_min, cfg.log_std_max)
    if deterministic:
        return squashed_gaussian.deterministic_action(mu)
    return squashed_gaussian.sample(key, mu, log_std, cfg.log_prob_eps)[0]


@partial(jax.jit, static_argnames=("cfg",))
def act_with_noise(
    policy_params: networks.MLPParams, obs: jax.Array, noise: jax.Array, cfg: SACConfig
) -> jax.Array:
    """`act`'s sample with its N(0, 1) noise (N, A) given: tanh(mu + sigma noise); `act`
    draws jax.random.normal(key, (N, A)) (same action to float32 rounding)."""
    mu, log_std = networks.policy_apply(policy_params, obs, cfg.log_std_min, cfg.log_std_max)
    return squashed_gaussian.sample_with_noise(noise, mu, log_std, cfg.log_prob_eps)[0]


def _policy_sample(params, obs, noise, cfg: SACConfig):
    mu, log_std = networks.policy_apply(params, obs, cfg.log_std_min, cfg.log_std_max)
    return squashed_gaussian.sample_with_noise(noise, mu, log_std, cfg.log_prob_eps)


def policy_loss(policy_params, q_params, log_alpha, obs, noise, cfg: SACConfig):
    """J_pi = mean(alpha log pi(a~|s) - min_j Q_j(s, a~)), a~ a fresh reparameterised sample
    (its N(0, 1) draw `noise` (B, A))."""
    action, log_pi = _policy_sample(policy_params, obs, noise, cfg)
    q_min = jnp.min(networks.q_apply(q_params, obs, action), axis=0)  # (B,)
    alpha = jnp.exp(log_alpha)
    return jnp.mean(alpha * log_pi - q_min), log_pi


def alpha_loss(log_alpha, log_pi, target_entropy: float):
    """J(log alpha) = -mean(log alpha (H_target - H)), H = -log pi detached (discor.pytorch)."""
    entropy = -jax.lax.stop_gradient(log_pi)
    return -jnp.mean(log_alpha * (target_entropy - entropy))


def q_target(policy_params, target_q_params, log_alpha, batch, noise, cfg: SACConfig):
    """y (B,) = R + discount [min_j Q'_j(s', a') - alpha log pi(a'|s')], no gradient; a' from
    the N(0, 1) draw `noise` (B, A)."""
    next_action, next_log_pi = _policy_sample(policy_params, batch["next_obs"], noise, cfg)
    q_next = jnp.min(networks.q_apply(target_q_params, batch["next_obs"], next_action), axis=0)
    soft_v = q_next - jnp.exp(log_alpha) * next_log_pi
    return jax.lax.stop_gradient(batch["reward"] + batch["discount"] * soft_v)


def q_loss(q_params, obs, action, target):
    """J_Q = sum_j mean((Q_j - y)^2), no factor 1/2 (discor.pytorch)."""
    q = networks.q_apply(q_params, obs, action)  # (num_q, B)
    return jnp.sum(jnp.mean((q - target[None]) ** 2, axis=1)), q


def _update(state: SACState, cfg: SACConfig, batch: dict) -> tuple[SACState, dict]:
    """One update drawing its noise from the state key (`update`, `update_many`)."""
    noise = draw_update_noise(state.key, batch["action"].shape[0], batch["action"].shape[-1])
    return _update_with_noise(state, cfg, batch, noise)


def _update_with_noise(
    state: SACState, cfg: SACConfig, batch: dict, noise: UpdateNoise
) -> tuple[SACState, dict]:
    opt_pi, opt_q, opt_alpha = _optimisers(cfg)
    act_dim = batch["action"].shape[-1]
    target_entropy = -float(act_dim)  # -|A| (Haarnoja et al. 2018b)
    key = jax.random.split(state.key, 3)[0]  # the state key advances as draw_update_noise's

    # 1. Policy step with the current alpha; the Q parameters receive no gradient.
    (loss_pi, log_pi), g_pi = jax.value_and_grad(policy_loss, has_aux=True)(
        state.policy_params, state.q_params, state.log_alpha, batch["obs"], noise.pi_eps, cfg
    )
    upd, policy_opt = opt_pi.update(g_pi, state.policy_opt, state.policy_params)
    policy_params = optax.apply_updates(state.policy_params, upd)

    # 2. Temperature step with log pi from step 1 (pre-update policy).
    loss_alpha, g_alpha = jax.value_and_grad(alpha_loss)(state.log_alpha, log_pi, target_entropy)
    upd, alpha_opt = opt_alpha.update(g_alpha, state.alpha_opt, state.log_alpha)
    log_alpha = optax.apply_updates(state.log_alpha, upd)

    # 3. Q step; the target uses the updated policy and the updated alpha.
    target = q_target(policy_params, state.target_q_params, log_alpha, batch, noise.next_eps, cfg)
    (loss_q, q), g_q = jax.value_and_grad(q_loss, has_aux=True)(
        state.q_params, batch["obs"], batch["action"], target
    )
    upd, q_opt = opt_q.update(g_q, state.q_opt, state.q_params)
    q_params = optax.apply_updates(state.q_params, upd)

    # 4. Polyak averaging of the target Q functions.
    target_q_params = optax.incremental_update(q_params, state.target_q_params, cfg.tau)

    new_state = SACState(
        policy_params=policy_params,
        q_params=q_params,
        target_q_params=target_q_params,
        log_alpha=log_alpha,
        policy_opt=policy_opt,
        q_opt=q_opt,
        alpha_opt=alpha_opt,
        key=key,
        update_step=state.update_step + 1,
    )
    metrics = {
        "losses/q": loss_q,
        "losses/policy": loss_pi,
        "losses/alpha": loss_alpha,
        "train/alpha": jnp.exp(log_alpha),
        "train/entropy": -jnp.mean(log_pi),
        "train/q_mean": jnp.mean(q),
        "train/target_mean": jnp.mean(target),
    }
    return new_state, metrics


@partial(jax.jit, static_argnames=("cfg",))
def update(state: SACState, cfg: SACConfig, batch: dict) -> tuple[SACState, dict]:
    """One gradient step on a batch of `BATCH_KEYS` arrays (leading axis B)."""
    return _update(state, cfg, batch)


@partial(jax.jit, static_argnames=("cfg",))
def update_with_noise(
    state: SACState, cfg: SACConfig, batch: dict, noise: UpdateNoise
) -> tuple[SACState, dict]:
    """`update` with its every random number given (`UpdateNoise`): the update of
    update(state, cfg, batch) for noise = draw_update_noise(state.key, B, A), equal to
    float32 rounding (another XLA program); the state key advances the same. A port checks
    its update on the stored noise (golden/sac/outputs.npz, `in/update_noise_*`)."""
    return _update_with_noise(state, cfg, batch, noise)


@partial(jax.jit, static_argnames=("cfg",))
def update_many(state: SACState, cfg: SACConfig, batches: dict) -> tuple[SACState, dict]:
    """K gradient steps in one call, `lax.scan` over batches stacked as (K, B, ...).

    Equal to K calls of `update` in order; metrics are averaged over the K steps.
    """
    state, metrics = jax.lax.scan(lambda s, b: _update(s, cfg, b), state, batches)
    return state, jax.tree_util.tree_map(jnp.mean, metrics)


def validate_batch(batch: dict, obs_dim: int, act_dim: int) -> None:
    """Raise ValueError naming the first missing, misshapen or non-finite field (host side)."""
    import numpy as np

    for k in BATCH_KEYS:
        if k not in batch:
            raise ValueError(f"batch lacks field {k!r} (needs {BATCH_KEYS})")
    b = np.shape(batch["obs"])[0]
    want = {
        "obs": (b, obs_dim),
        "action": (b, act_dim),
        "reward": (b,),
        "next_obs": (b, obs_dim),
        "discount": (b,),
    }
    for k, shape in want.items():
        arr = np.asarray(batch[k])
        if arr.shape != shape:
            raise ValueError(f"batch field {k!r} has shape {arr.shape}, expected {shape}")
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(f"batch field {k!r} is not finite (first at index {bad})")
