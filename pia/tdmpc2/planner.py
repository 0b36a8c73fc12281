"""MPPI planning in latent space with an uncertainty penalty ([T] `_plan`, Section 3.4).

`mppi` is the generic loop over a value function (tested on a toy model); `plan` is the jitted
entry point over a batch of E environments, each with its own warm start, passed in and
returned as arrays so that one compilation serves every step. Shapes: H horizon, N population,
A action, L latent, K Qs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import TDMPC2Config
from pia.tdmpc2.math import two_hot_inv

TRACES = {"plan": 0}
"""Times `plan` was traced (incremented at trace time only); tests check it stays at one."""


class PlanOutput(NamedTuple):
    action: jax.Array  # (E, A) in [-1, 1]
    mean: jax.Array  # (E, H, A) final MPPI mean: pass back as `prev_mean` next step
    std: jax.Array  # (E, H, A) final MPPI std
    value: jax.Array  # (E,) weighted mean value of the final elites


def warm_start(prev_mean: jax.Array, is_first: jax.Array) -> jax.Array:
    """(H, A) initial mean: previous mean shifted one step and 0 appended; 0 at episode start."""
    shifted = jnp.concatenate([prev_mean[1:], jnp.zeros_like(prev_mean[:1])], axis=0)
    return jnp.where(is_first, 0.0, shifted)


class PlanNoise(NamedTuple):
    """Every random number one environment's plan call uses, as arrays ([T] draws them inline
    from torch's RNG): `draw_noise` draws them from a key; a port given them reproduces the
    plan without JAX's PRNG (golden/tdmpc2/ stores them). I iterations, H horizon, N
    population, Np prior trajectories, A action, E_l elites."""

    pi_eps: jax.Array  # (H, Np, A) standard normals of the prior trajectories' actions
    gauss: jax.Array  # (I, H, N - Np, A) standard normals of the sampled sequences
    pairs: jax.Array  # (I, 2) int32: the two Q heads averaged in the bootstrap, per iteration
    value_pi_eps: jax.Array  # (I, H, N, A) noise of pi(z_{t+1}), t = 0..H-1, per iteration
    gumbel: jax.Array  # (E_l,) Gumbel noise of the elite pick
    explore_eps: jax.Array  # (A,) standard normal of the exploration noise


def draw_value_noise(key: jax.Array, cfg: TDMPC2Config, n: int, act_dim: int):
    """(pair (2,), pi_eps (H, n, A)) of one `estimate_value` call, drawn from `key`."""
    k_pair, k_pi = jax.random.split(key)
    keys = jax.random.split(k_pi, cfg.horizon + 1)[1:]  # keys[t] draws pi at z_{t+1}
    pi_eps = jax.vmap(lambda k: jax.random.normal(k, (n, act_dim)))(keys)
    return wm.pick_two(k_pair, cfg.num_q), pi_eps


def draw_noise(key: jax.Array, cfg: TDMPC2Config, act_dim: int) -> PlanNoise:
    """The PlanNoise of one environment's plan call with `key`."""
    H, A = cfg.horizon, act_dim
    k_pi, k_mppi, k_explore = jax.random.split(key, 3)
    pi_keys = jax.random.split(k_pi, H)
    pi_eps = jax.vmap(lambda k: jax.random.normal(k, (cfg.num_pi_trajs, A)))(pi_keys)
    k_gauss, k_values, k_pick = jax.random.split(k_mppi, 3)
    gauss = jax.random.normal(k_gauss, (cfg.iterations, H, cfg.num_gaussian, A))
    pairs, value_pi_eps = jax.vmap(lambda k: draw_value_noise(k, cfg, cfg.num_samples, A))(
        jax.random.split(k_values, cfg.iterations)
    )
    gumbel = jax.random.gumbel(k_pick, (cfg.num_elites,))
    return PlanNoise(pi_eps, gauss, pairs, value_pi_eps, gumbel, jax.random.normal(k_explore, (A,)))


def mppi(
    value_fn: Callable,
    value_noise,
    pi_actions: jax.Array,
    init_mean: jax.Array,
    gauss: jax.Array,
    gumbel: jax.Array,
    cfg: TDMPC2Config,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Iterate MPPI and draw the action ([T] _plan, steps 2-4 of reference/tdmpc2.md).

    Args:
        value_fn: (actions (H, N, A), noise of one iteration) -> (N,) trajectory values.
        value_noise: a pytree of arrays with leading axis I, value_fn's noise per iteration.
        pi_actions: (H, Np, A) policy-prior trajectories, fixed across iterations.
        init_mean: (H, A) warm-started mean; the std always starts at max_std.
        gauss: (I, H, N - Np, A) standard normals; gumbel: (E_l,) Gumbel noise of the pick.
    Returns:
        first action of a Gumbel-max drawn elite (A,), final mean (H, A), std (H, A), value ().
    """
    H, A = init_mean.shape

    def iteration(carry, inputs):
        mean, std, _, _ = carry
        eps, noise = inputs
        sampled = jnp.clip(mean[:, None] + std[:, None] * eps, -1.0, 1.0)  # (H, N - Np, A)
        actions = jnp.concatenate([pi_actions, sampled], axis=1)  # (H, N, A)
        values = jnp.nan_to_num(value_fn(actions, noise), nan=0.0)  # (N,)
        elite_values, idx = jax.lax.top_k(values, cfg.num_elites)  # (E_l,)
        elites = actions[:, idx]  # (H, E_l, A)
        score = jnp.exp(cfg.temperature * (elite_values - elite_values.max()))
        w = score / score.sum()  # (E_l,)
        denom = w.sum() + 1e-9
        mean = jnp.einsum("e,hea->ha", w, elites) / denom
        var = jnp.einsum("e,hea->ha", w, (elites - mean[:, None]) ** 2) / denom
        std = jnp.clip(jnp.sqrt(var), cfg.min_std, cfg.max_std)
        return (mean, std, elites, w), jnp.sum(w * elite_values)

    init = (
        init_mean,
        jnp.full_like(init_mean, cfg.max_std),
        jnp.zeros((H, cfg.num_elites, A), init_mean.dtype),
        jnp.zeros((cfg.num_elites,), init_mean.dtype),
    )
    (mean, std, elites, w), values = jax.lax.scan(iteration, init, (gauss, value_noise))
    pick = jnp.argmax(jnp.log(w) + gumbel)  # Gumbel-max ~ Cat(w)
    return elites[0, pick], mean, std, values[-1]


def estimate_value(
    params: dict,
    cfg: TDMPC2Config,
    z: jax.Array,
    actions: jax.Array,
    task: jax.Array,
    key: jax.Array,
) -> jax.Array:
    """`estimate_value_with_noise` with its Q pair and policy noise drawn from `key`."""
    pair, pi_eps = draw_value_noise(key, cfg, z.shape[0], actions.shape[-1])
    return estimate_value_with_noise(params, cfg, z, actions, task, pair, pi_eps)


def estimate_value_with_noise(
    params: dict,
    cfg: TDMPC2Config,
    z: jax.Array,
    actions: jax.Array,
    task: jax.Array,
    pair: jax.Array,
    pi_eps: jax.Array,
) -> jax.Array:
    """(N,) penalised value of action sequences (H, N, A) from latents z (N, L); pair (2,):
    the two Q heads averaged in the bootstrap; pi_eps (H, N, A): the noise of pi(z_{t+1}).

    V = sum_t gamma^t [R(z_t, a_t) - pen_t] + gamma^H [mean of 2 random Q(z_H, pi(z_H)) - pen_H]
    with pen from cfg.uncertainty (reference/tdmpc2.md, "Uncertainty penalty"):
    - 'tdmpc2': c |mean_kn Q| std_k Q(z_{t+1}, pi(z_{t+1})) for z_1..z_H, each once, the
      penalty of z_{t+1} discounted like the reward at t; the Qs at z_H are reused for V.
    - 'fowm': c std_k Q(z_t, a_t) at every candidate step and at (z_H, pi(z_H)).
    No dropout at planning time; std is the unbiased (ddof=1) ensemble std, as torch's.
    With cfg.episodic ([T] `_estimate_value`), a trajectory is dead from the first predicted
    latent with P(terminated) > 0.5 on: the reward of the step that arrives there still counts,
    later rewards, the penalties of dead latents and the bootstrap Q do not.
    """
    c = cfg.uncertainty_coef

    def q_all(z_, a_):  # (K, N)
        return two_hot_inv(wm.Q(params["q"], cfg, z_, a_, task), cfg.vmin, cfg.vmax)

    def alive_after(z_next, alive):  # (N,) 1 until a predicted termination, then 0
        if not cfg.episodic:
            return alive
        dead = jax.nn.sigmoid(wm.termination_logit(params, cfg, z_next, task)) > 0.5
        return alive * (1.0 - dead.astype(alive.dtype))

    def step(carry, inputs):
        z_t, ret, disc, alive = carry
        a_t, eps_t = inputs
        r_t = two_hot_inv(wm.reward(params, cfg, z_t, a_t, task), cfg.vmin, cfg.vmax)  # (N,)
        pen_t = jnp.zeros_like(r_t)
        if cfg.uncertainty == "fowm":
            pen_t = c * jnp.std(q_all(z_t, a_t), axis=0, ddof=1)
        z_next = wm.next(params, cfg, z_t, a_t, task)
        alive_next = alive_after(z_next, alive)
        qs = jnp.zeros((cfg.num_q, z.shape[0]), z.dtype)
        if cfg.uncertainty == "tdmpc2":
            a_pi, _ = wm.pi_with_noise(params, cfg, z_next, task, eps_t)
            qs = q_all(z_next, a_pi)
            # the penalty belongs to z_{t+1}: none once the trajectory has ended there
            pen_t = alive_next * c * jnp.abs(jnp.mean(qs)) * jnp.std(qs, axis=0, ddof=1)
        else:
            pen_t = alive * pen_t
        ret = ret + disc * (alive * r_t - pen_t)
        return (z_next, ret, disc * cfg.discount, alive_next), qs

    zeros = jnp.zeros((z.shape[0],), z.dtype)
    # pi_eps[t] draws the policy action at z_{t+1}, whichever form, so all forms agree
    # exactly when the coefficient is 0.
    (z_H, ret, disc, alive), qs_steps = jax.lax.scan(
        step, (z, zeros, jnp.float32(1.0), jnp.ones_like(zeros)), (actions, pi_eps)
    )
    if cfg.uncertainty == "tdmpc2":
        q_H = qs_steps[-1][pair]  # (2, N): already at (z_H, pi(z_H)), penalised in the scan
        pen_H = zeros
    else:
        a_pi, _ = wm.pi_with_noise(params, cfg, z_H, task, pi_eps[-1])
        if cfg.uncertainty == "fowm":
            q_all_H = q_all(z_H, a_pi)  # (K, N)
            q_H, pen_H = q_all_H[pair], c * jnp.std(q_all_H, axis=0, ddof=1)
        else:  # only the two drawn heads are evaluated
            q_logits = wm.Q(wm.select_members(params["q"], pair), cfg, z_H, a_pi, task)
            q_H, pen_H = two_hot_inv(q_logits, cfg.vmin, cfg.vmax), zeros
    return ret + disc * alive * (jnp.mean(q_H, axis=0) - pen_H)


def plan_one(
    params: dict,
    cfg: TDMPC2Config,
    obs: jax.Array,
    task: jax.Array,
    prev_mean: jax.Array,
    is_first: jax.Array,
    explore: jax.Array,
    noise: PlanNoise,
) -> PlanOutput:
    """Plan for one environment: obs (D,), task (T,), prev_mean (H, A), scalars otherwise,
    with every random number given by `noise`."""
    z = wm.encode(params, cfg, obs, task)  # (L,)

    def pi_step(z_t, eps):
        a, _ = wm.pi_with_noise(params, cfg, z_t, task, eps)
        return wm.next(params, cfg, z_t, a, task), a

    z_pi = jnp.broadcast_to(z, (cfg.num_pi_trajs, z.shape[-1]))
    _, pi_actions = jax.lax.scan(pi_step, z_pi, noise.pi_eps)  # (H, Np, A)
    z_all = jnp.broadcast_to(z, (cfg.num_samples, z.shape[-1]))  # (N, L)

    def value_fn(actions, value_noise):
        pair, pi_eps = value_noise
        return estimate_value_with_noise(params, cfg, z_all, actions, task, pair, pi_eps)

    if cfg.prior_mean:  # the prior's deterministic trajectory (pi without noise: tanh(mu))

        def prior_step(z_t, _):
            a, _ = wm.pi(params, cfg, z_t, task, None)
            return wm.next(params, cfg, z_t, a, task), a

        _, init_mean = jax.lax.scan(prior_step, z, None, length=cfg.horizon)  # (H, A)
    else:
        init_mean = warm_start(prev_mean, is_first)
    value_noise = (noise.pairs, noise.value_pi_eps)
    action, mean, std, value = mppi(
        value_fn, value_noise, pi_actions, init_mean, noise.gauss, noise.gumbel, cfg
    )
    action = action + explore * std[0] * noise.explore_eps
    return PlanOutput(jnp.clip(action, -1.0, 1.0), mean, std, value)


_plan_batch = jax.vmap(plan_one, in_axes=(None, None, 0, 0, 0, 0, None, 0))


def _plan(params, cfg, obs, task, prev_mean, is_first, explore, key) -> PlanOutput:
    TRACES["plan"] += 1
    keys = jax.random.split(key, obs.shape[0])
    noise = jax.vmap(lambda k: draw_noise(k, cfg, prev_mean.shape[-1]))(keys)
    return _plan_batch(params, cfg, obs, task, prev_mean, is_first, explore, noise)


def _plan_with_noise(params, cfg, obs, task, prev_mean, is_first, explore, noise) -> PlanOutput:
    TRACES["plan"] += 1
    return _plan_batch(params, cfg, obs, task, prev_mean, is_first, explore, noise)


plan = jax.jit(_plan, static_argnames="cfg")
"""plan(params, cfg, obs (E, D), task (E, T), prev_mean (E, H, A), is_first (E,) bool,
explore () float32 (1 adds sigma_0 noise, 0 for evaluation), key) -> PlanOutput."""

plan_with_noise = jax.jit(_plan_with_noise, static_argnames="cfg")
"""`plan` with the noise of every environment given: a PlanNoise whose arrays have a leading
axis E (`draw_noise` per environment; golden/tdmpc2/ stores them for ports)."""
