"""Uncertainty-penalised MPPI planning in latent space, as FOWM / TD-MPC v1 ([F] `plan`,
`estimate_value`; reference/fowm.md "Planner").

All randomness of a plan call is an explicit `PlanNoise` of arrays, drawn up front by
`draw_noise` (from a key) or given (golden files, ports to other frameworks): `plan_one` is a
deterministic function of parameters, inputs and noise. Shapes: H horizon, N Gaussian
samples, Np policy trajectories, P = N + Np population, I iterations, A action, L latent.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pia.fowm import model
from pia.fowm.config import FOWMConfig

TRACES = {"plan": 0}
"""Times the jitted planners were traced; tests check one compilation per configuration."""


class PlanNoise(NamedTuple):
    """Every random number of one plan call (leading (E,) axis when batched over envs)."""

    pi_traj: jax.Array  # (H, Np, A) N(0, 1): sampling noise of the policy trajectories
    sample: jax.Array  # (I, H, N, A) N(0, 1): the Gaussian population of each iteration
    terminal: jax.Array  # (I, P, A) N(0, 1): policy noise at z_H in each value estimate
    pair: jax.Array  # (I, 2) int32: the two random Qs of each iteration's terminal min
    pick: jax.Array  # () U[0, 1): draws the executed elite (inverse CDF of the scores)
    explore: jax.Array  # (A,) N(0, 1): exploration noise on the executed action


class PlanOutput(NamedTuple):
    action: jax.Array  # (E, A) in [-1, 1]
    mean: jax.Array  # (E, H, A) momentum-mixed mean: pass back as `prev_mean` next step
    std: jax.Array  # (E, H, A) last iteration's elite std
    value: jax.Array  # (E,) score-weighted mean value of the final elites


def draw_noise(key: jax.Array, cfg: FOWMConfig, act_dim: int) -> PlanNoise:
    """The noise of one plan call for one env."""
    H, N, Np, P, I, A = (
        cfg.horizon,
        cfg.num_samples,
        cfg.num_pi_trajs,
        cfg.population,
        cfg.iterations,
        act_dim,
    )
    k_pi, k_s, k_t, k_pair, k_pick, k_e = jax.random.split(key, 6)
    return PlanNoise(
        pi_traj=jax.random.normal(k_pi, (H, Np, A)),
        sample=jax.random.normal(k_s, (I, H, N, A)),
        terminal=jax.random.normal(k_t, (I, P, A)),
        pair=jax.vmap(lambda k: model.pick_two(k, cfg.num_q))(jax.random.split(k_pair, I)),
        pick=jax.random.uniform(k_pick, ()),
        explore=jax.random.normal(k_e, (A,)),
    )


def warm_start(prev_mean: jax.Array, is_first: jax.Array) -> jax.Array:
    """(H, A): the previous mean shifted one step with 0 appended; 0 at an episode start
    ([F]: mean[:-1] = prev_mean[1:] unless t0)."""
    shifted = jnp.concatenate([prev_mean[1:], jnp.zeros_like(prev_mean[:1])], axis=0)
    return jnp.where(is_first, 0.0, shifted)


def _ensemble_std(q_all: jax.Array) -> jax.Array:
    """Unbiased (ddof 1, torch's default) std over the K heads: (K, P) -> (P,)."""
    return jnp.std(q_all, axis=0, ddof=1)


def estimate_value(
    params: dict,
    cfg: FOWMConfig,
    z: jax.Array,
    actions: jax.Array,
    task: jax.Array,
    terminal_eps: jax.Array,
    pair: jax.Array,
) -> jax.Array:
    """(P,) penalised value of action sequences (H, P, A) from latents z (P, L):

    G = sum_t gamma^t [R(z_t, a_t) - lambda std_k Q_k(z_t, a_t)]
        + gamma^H [min(Q_i, Q_j)(z_H, a_H) - lambda std_k Q_k(z_H, a_H)],
    a_H = pi(z_H) + clip(min_std eps, +-0.3) ([F] estimate_value; one random pair (i, j)).
    """
    lam = cfg.uncertainty_coef

    def step(carry, a_t):
        z_t, ret, disc = carry
        if lam > 0:
            ret = ret - disc * lam * _ensemble_std(model.Q(params["q"], z_t, a_t, task))
        ret = ret + disc * model.reward(params, z_t, a_t, task)
        return (model.next(params, z_t, a_t, task), ret, disc * cfg.discount), None

    zeros = jnp.zeros(z.shape[:-1], z.dtype)
    (z_H, ret, disc), _ = jax.lax.scan(step, (z, zeros, jnp.float32(1.0)), actions)
    a_H = model.pi_sample(
        model.pi(params, z_H, task), terminal_eps, cfg.min_std, cfg.policy_noise_clip
    )
    if lam > 0:
        q_all = model.Q(params["q"], z_H, a_H, task)  # (K, P)
        return ret + disc * (jnp.min(q_all[pair], axis=0) - lam * _ensemble_std(q_all))
    return ret + disc * model.Q_min2(params["q"], pair, z_H, a_H, task)


def plan_one(
    params: dict,
    cfg: FOWMConfig,
    obs: jax.Array,
    task: jax.Array,
    prev_mean: jax.Array,
    is_first: jax.Array,
    explore: jax.Array,
    noise: PlanNoise,
) -> PlanOutput:
    """Plan for one env: obs (D,), task (T,), prev_mean (H, A), is_first/explore scalars."""
    z = model.encode(params, obs, task)  # (L,)

    def pi_step(z_t, eps):  # policy trajectories, sampled once and fixed over iterations
        a = model.pi_sample(model.pi(params, z_t, task), eps, cfg.min_std, cfg.policy_noise_clip)
        return model.next(params, z_t, a, task), a

    z_pi = jnp.broadcast_to(z, (cfg.num_pi_trajs, z.shape[-1]))
    _, pi_actions = jax.lax.scan(pi_step, z_pi, noise.pi_traj)  # (H, Np, A)
    z_pop = jnp.broadcast_to(z, (cfg.population, z.shape[-1]))  # (P, L)

    def iteration(carry, inputs):
        mean, std, _, _ = carry
        eps, terminal_eps, pair = inputs
        sampled = jnp.clip(mean[:, None] + std[:, None] * eps, -1.0, 1.0)  # (H, N, A)
        actions = jnp.concatenate([sampled, pi_actions], axis=1)  # (H, P, A), [F] order
        values = estimate_value(params, cfg, z_pop, actions, task, terminal_eps, pair)
        values = jnp.nan_to_num(values, nan=0.0)  # (P,)
        elite_values, idx = jax.lax.top_k(values, cfg.num_elites)
        elites = actions[:, idx]  # (H, Ne, A)
        score = jnp.exp(cfg.temperature * (elite_values - elite_values.max()))
        score = score / score.sum()  # (Ne,)
        denom = score.sum() + 1e-9
        elite_mean = jnp.einsum("e,hea->ha", score, elites) / denom
        var = jnp.einsum("e,hea->ha", score, (elites - elite_mean[:, None]) ** 2) / denom
        std = jnp.clip(jnp.sqrt(var), cfg.min_std, cfg.max_std)
        mean = cfg.momentum * mean + (1.0 - cfg.momentum) * elite_mean
        return (mean, std, elites, score), jnp.sum(score * elite_values)

    init_mean = warm_start(prev_mean, is_first)
    A = init_mean.shape[-1]
    init = (
        init_mean,
        jnp.full_like(init_mean, cfg.max_std),
        jnp.zeros((cfg.horizon, cfg.num_elites, A), init_mean.dtype),
        jnp.zeros((cfg.num_elites,), init_mean.dtype),
    )
    (mean, std, elites, score), values = jax.lax.scan(
        iteration, init, (noise.sample, noise.terminal, noise.pair)
    )
    # [F] draws the executed elite with probabilities `score`: inverse CDF of one uniform.
    pick = jnp.minimum(
        jnp.searchsorted(jnp.cumsum(score), noise.pick, side="right"), cfg.num_elites - 1
    )
    action = elites[0, pick] + explore * std[0] * noise.explore
    return PlanOutput(jnp.clip(action, -1.0, 1.0), mean, std, values[-1])


def _plan(params, cfg, obs, task, prev_mean, is_first, explore, noise) -> PlanOutput:
    TRACES["plan"] += 1
    return jax.vmap(plan_one, in_axes=(None, None, 0, 0, 0, 0, None, 0))(
        params, cfg, obs, task, prev_mean, is_first, explore, noise
    )


plan = jax.jit(_plan, static_argnames="cfg")
"""plan(params, cfg, obs (E, D), task (E, T), prev_mean (E, H, A), is_first (E,) bool,
explore () float32 (1: exploration noise, 0: evaluation), noise PlanNoise (E, ...))."""


def _draw_noise_batch(key, cfg, num_envs: int, act_dim: int) -> PlanNoise:
    return jax.vmap(lambda k: draw_noise(k, cfg, act_dim))(jax.random.split(key, num_envs))


draw_noise_batch = jax.jit(_draw_noise_batch, static_argnames=("cfg", "num_envs", "act_dim"))
"""draw_noise_batch(key, cfg, num_envs, act_dim) -> PlanNoise with a leading (E,) axis: one
independent draw per env (the key is split E ways)."""
