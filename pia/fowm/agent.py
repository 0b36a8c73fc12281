"""FOWM agent: explicit state, `init`, `update` / `update_many` (jitted), `act` (planner over
a batch of envs), `act_policy`, `save` / `load`. Mirrors pia.tdmpc2.agent (same batch dict,
same `act` signature) so the pipeline can swap one for the other; reference/fowm.md "API".

One update ([F] `update` then `update_pi`; reference/fowm.md "Update"):
1. targets, no gradient: z'_t = h(o_{t+1}) online, zbar_t = h'(o_{t+1}) target encoder,
   y_t = r_t + gamma (1 - d_t) V(z'_t);
2. rollout z_0 = h(o_0), z_{t+1} = d(z_t, a_t); V target sg min2 Q'(z_t, a_t) (target Qs);
3. L = mean_b [20 L_cons + 0.5 L_rew + 0.1 L_Q + 0.1 L_V] / H; clip 10; Adam;
4. AWR policy on sg z_t with the updated V and the (not yet averaged) target Qs; clip; Adam;
5. every `target_update_freq` updates (counter even): Polyak encoder and Qs, tau 0.01.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pia import checkpoint
from pia.arrays import finite, int_ids
from pia.arrays import initial_mean as initial_mean  # part of the agent API (act, run_episode)
from pia.fowm import losses, model
from pia.fowm.config import FOWMConfig
from pia.fowm.planner import PlanOutput, draw_noise_batch, plan

TRACES = {"update": 0, "update_many": 0, "policy": 0}
"""Times the jitted entry points were traced (one compilation per configuration, tested)."""
CHECKPOINT_FORMAT = "pia.fowm.state/1"
BATCH_KEYS = ("obs", "action", "reward", "terminated")
"""SequenceSampler fields: obs (B, H+1, D), action (B, H, A) in [-1, 1], reward (B, H),
terminated (B, H); plus track_id, source_id (B,) ints when task_conditioning = 'all'."""


class FOWMState(NamedTuple):
    params: dict  # {encoder, dynamics, reward, pi, q (K stacked), v}
    target: dict  # Polyak copies {encoder, q} ([F] EMAs only these two)
    wm_opt: optax.OptState  # Adam over all but pi
    pi_opt: optax.OptState  # Adam over pi
    key: jax.Array  # (2,) uint32 PRNG key
    step: jax.Array  # () int32 updates done


def _split(params: dict) -> tuple[dict, dict]:
    return {k: v for k, v in params.items() if k != "pi"}, params["pi"]


def _optimisers(cfg: FOWMConfig) -> tuple[optax.GradientTransformation, ...]:
    """Global-norm clip then Adam (torch defaults), world model and policy separately ([F])."""

    def tx():
        return optax.chain(optax.clip_by_global_norm(cfg.grad_clip_norm), optax.adam(cfg.lr))

    return tx(), tx()


def init(key: jax.Array, cfg: FOWMConfig, obs_dim: int, act_dim: int) -> FOWMState:
    """Fresh state from a raw (2,) uint32 key; targets start as exact copies ([F] deepcopy)."""
    k_params, k_state = jax.random.split(key)
    params = model.init(k_params, cfg, obs_dim, act_dim)
    wm_params, pi_params = _split(params)
    wm_tx, pi_tx = _optimisers(cfg)
    return FOWMState(
        params=params,
        target=jax.tree_util.tree_map(jnp.copy, {"encoder": params["encoder"], "q": params["q"]}),
        wm_opt=wm_tx.init(wm_params),
        pi_opt=pi_tx.init(pi_params),
        key=k_state,
        step=jnp.int32(0),
    )


def dims(state: FOWMState, cfg: FOWMConfig) -> tuple[int, int]:
    """(obs_dim, act_dim) read off the parameter shapes."""
    obs_dim = state.params["encoder"][0]["w"].shape[0] - cfg.task_dim
    return int(obs_dim), int(state.params["pi"][-1]["w"].shape[1])


def _update(state: FOWMState, cfg: FOWMConfig, batch: dict) -> tuple[FOWMState, dict]:
    obs = jnp.swapaxes(batch["obs"], 0, 1)  # (H+1, B, D)
    action = jnp.swapaxes(batch["action"], 0, 1)  # (H, B, A)
    reward = jnp.swapaxes(batch["reward"], 0, 1)  # (H, B)
    terminated = jnp.swapaxes(batch["terminated"], 0, 1)  # (H, B)
    task = model.task_vector(cfg, batch["track_id"], batch["source_id"])  # (B, T)
    H = action.shape[0]
    key, k_v_pair, k_pi_pair = jax.random.split(state.key, 3)
    params, target = state.params, state.target

    # 1. Targets (no gradient).
    next_z = jax.lax.stop_gradient(model.encode(params, obs[1:], task))  # (H, B, L)
    z_target = jax.lax.stop_gradient(model.encode(target, obs[1:], task))  # (H, B, L)
    td = losses.td_target(reward, terminated, model.V(params, next_z, task), cfg.discount)
    v_pair = model.pick_two(k_v_pair, cfg.num_q)

    # 2-3. Rollout and world-model loss (gradients through the rollout into the encoder).
    def wm_loss(wm_params):
        p = {**wm_params, "pi": params["pi"]}
        z0 = model.encode(p, obs[0], task)  # (B, L)

        def roll(z, a):
            z_next = model.next(p, z, a, task)
            return z_next, (z_next, model.reward(p, z, a, task))

        _, (zs, r_pred) = jax.lax.scan(roll, z0, action)  # (H, B, L) z_1..z_H, (H, B)
        z_in = jnp.concatenate([z0[None], zs[:-1]], axis=0)  # (H, B, L) z_0..z_{H-1}
        v_target = model.Q_min2(target["q"], v_pair, jax.lax.stop_gradient(z_in), action, task)
        q_pred = model.Q(p["q"], z_in, action, task)  # (K, H, B)
        v_pred = model.V(p, z_in, task)  # (H, B)
        cons = losses.consistency_loss(zs, z_target, cfg.rho)  # (B,)
        rew = losses.reward_loss(r_pred, reward, cfg.rho)
        q_l = losses.q_loss(q_pred, td, cfg.rho)
        v_l = losses.v_loss(v_pred, v_target, cfg.expectile, cfg.rho)
        total = (
            cfg.consistency_coef * cons
            + cfg.reward_coef * rew
            + cfg.value_coef * q_l
            + cfg.value_coef * v_l
        )
        aux = (jnp.mean(cons), jnp.mean(rew), jnp.mean(q_l), jnp.mean(v_l), z_in, q_pred, v_pred)
        return jnp.mean(total) / H, aux

    wm_params, pi_params = _split(params)
    wm_tx, pi_tx = _optimisers(cfg)
    (wm_total, aux), wm_grads = jax.value_and_grad(wm_loss, has_aux=True)(wm_params)
    cons, rew, q_l, v_l, z_in, q_pred, v_pred = aux
    updates, wm_opt = wm_tx.update(wm_grads, state.wm_opt, wm_params)
    wm_params = optax.apply_updates(wm_params, updates)

    # 4. AWR policy on stopped latents: updated V, target Qs (before this step's Polyak).
    z_in = jax.lax.stop_gradient(z_in)
    v_new = model.V(wm_params, z_in, task)  # (H, B)
    q_t = model.Q_min2(target["q"], model.pick_two(k_pi_pair, cfg.num_q), z_in, action, task)
    weights = losses.awr_weights(q_t, v_new, cfg.awr_beta, cfg.awr_max_weight)  # (H, B)

    def pi_loss(pi_p):
        return losses.policy_loss(model.pi({"pi": pi_p}, z_in, task), action, weights, cfg.rho)

    pi_total, pi_grads = jax.value_and_grad(pi_loss)(pi_params)
    updates, pi_opt = pi_tx.update(pi_grads, state.pi_opt, pi_params)
    pi_params = optax.apply_updates(pi_params, updates)

    # 5. Polyak target encoder and Qs every target_update_freq updates ([F] step % freq == 0).
    online = {"encoder": wm_params["encoder"], "q": wm_params["q"]}
    do = (state.step % cfg.target_update_freq) == 0
    new_target = jax.tree_util.tree_map(
        lambda t, o: jnp.where(do, t + cfg.tau * (o - t), t), target, online
    )
    new_state = FOWMState(
        params={**wm_params, "pi": pi_params},
        target=new_target,
        wm_opt=wm_opt,
        pi_opt=pi_opt,
        key=key,
        step=state.step + 1,
    )
    metrics = {
        "fowm/consistency_loss": cons,
        "fowm/reward_loss": rew,
        "fowm/q_loss": q_l,
        "fowm/v_loss": v_l,
        "fowm/wm_loss": wm_total,
        "fowm/pi_loss": pi_total,
        "fowm/q_mean": jnp.mean(q_pred),
        "fowm/v_mean": jnp.mean(v_pred),
        "fowm/adv_mean": jnp.mean(q_t - v_new),
        "fowm/awr_weight_mean": jnp.mean(weights),
        "fowm/td_target_mean": jnp.mean(td),
        "fowm/wm_grad_norm": optax.tree.norm(wm_grads),
        "fowm/pi_grad_norm": optax.tree.norm(pi_grads),
    }
    return new_state, metrics


def _update_traced(state, cfg, batch):
    TRACES["update"] += 1
    return _update(state, cfg, batch)


def _update_many_traced(state, cfg, batches):
    TRACES["update_many"] += 1
    state, metrics = jax.lax.scan(lambda s, b: _update(s, cfg, b), state, batches)
    return state, jax.tree_util.tree_map(jnp.mean, metrics)


update_jit = jax.jit(_update_traced, static_argnames="cfg")
update_many_jit = jax.jit(_update_many_traced, static_argnames="cfg")


def _task_ids(cfg: FOWMConfig, batch: dict, shape: tuple[int, ...]) -> dict:
    """Checked ids when conditioning on the task; zeros (unused) otherwise."""
    if cfg.task_conditioning == "none":
        zeros = np.zeros(shape, np.int32)
        return {"track_id": zeros, "source_id": zeros}
    missing = [k for k in ("track_id", "source_id") if batch.get(k) is None]
    if missing:
        raise ValueError(f"task_conditioning='all' needs {missing}")
    return {
        "track_id": int_ids("track_id", batch["track_id"], cfg.num_tracks, shape),
        "source_id": int_ids("source_id", batch["source_id"], cfg.num_sources, shape),
    }


def check_batch(batch: dict, cfg: FOWMConfig, obs_dim: int, act_dim: int, lead=()) -> dict:
    """Validate and cast a SequenceSampler batch (`lead` = (K,) for a stack of K batches);
    actions are clipped to [-1, 1]."""
    missing = [k for k in BATCH_KEYS if k not in batch]
    if missing:
        raise ValueError(f"batch is missing {missing}")
    n = len(lead)
    B = np.shape(batch["obs"])[n] if np.ndim(batch["obs"]) == n + 3 else -1
    H = cfg.horizon
    return {
        "obs": finite("obs", batch["obs"], (*lead, B, H + 1, obs_dim)),
        "action": np.clip(finite("action", batch["action"], (*lead, B, H, act_dim)), -1, 1),
        "reward": finite("reward", batch["reward"], (*lead, B, H)),
        "terminated": finite("terminated", batch["terminated"], (*lead, B, H)),
        **_task_ids(cfg, batch, (*lead, B)),
    }


def update(state: FOWMState, cfg: FOWMConfig, batch: dict) -> tuple[FOWMState, dict]:
    """One gradient step on a batch-major sequence batch (`BATCH_KEYS`, horizon cfg.horizon:
    SequenceSampler(datasets, horizon=cfg.horizon)). Metrics: flat dict, `fowm/` keys."""
    obs_dim, act_dim = dims(state, cfg)
    return update_jit(state, cfg, check_batch(batch, cfg, obs_dim, act_dim))


def update_many(state: FOWMState, cfg: FOWMConfig, batches: dict) -> tuple[FOWMState, dict]:
    """K steps in one call (`lax.scan` over batches stacked (K, B, ...)); equal to K calls of
    `update` in order (tested); metrics are means over the K steps."""
    obs_dim, act_dim = dims(state, cfg)
    K = np.shape(batches["obs"])[0] if np.ndim(batches["obs"]) == 4 else -1
    return update_many_jit(state, cfg, check_batch(batches, cfg, obs_dim, act_dim, lead=(K,)))


def _obs_and_task(cfg: FOWMConfig, obs_dim: int, obs, track_id, source_id):
    """Checked (E, D) observations and their (E, T) task vectors."""
    obs = np.asarray(obs, np.float32)
    E = obs.shape[0] if obs.ndim == 2 else -1
    obs = finite("obs", obs, (E, obs_dim))
    ids = _task_ids(cfg, {"track_id": track_id, "source_id": source_id}, (E,))
    return obs, model.task_vector(cfg, ids["track_id"], ids["source_id"])


def act(
    state: FOWMState,
    cfg: FOWMConfig,
    obs,
    track_id,
    source_id,
    prev_mean,
    is_first,
    explore: bool = True,
) -> tuple[FOWMState, PlanOutput]:
    """Plan for E envs at once (same signature as pia.tdmpc2.agent.act).

    Args:
        obs: (E, D); track_id, source_id: (E,) ints or None without task conditioning;
        prev_mean: (E, H, A) the last call's `mean` (or `initial_mean`); is_first: (E,) bool,
        True at an episode start; explore: add the elite-std noise (training) or not (eval).
    Returns:
        (state with its key advanced, PlanOutput(action (E, A) in [-1, 1], mean, std, value)).
    """
    obs_dim, act_dim = dims(state, cfg)
    obs, task = _obs_and_task(cfg, obs_dim, obs, track_id, source_id)
    E = obs.shape[0]
    prev_mean = finite("prev_mean", prev_mean, (E, cfg.horizon, act_dim))
    is_first = np.asarray(is_first, bool).reshape(E)
    key, k_plan = jax.random.split(state.key)
    noise = draw_noise_batch(k_plan, cfg, E, act_dim)
    out = plan(state.params, cfg, obs, task, prev_mean, is_first, jnp.float32(explore), noise)
    return state._replace(key=key), out


def _policy_action(params, cfg, obs, task, explore, key):
    TRACES["policy"] += 1
    mean = model.pi(params, model.encode(params, obs, task), task)
    eps = jax.random.normal(key, mean.shape)
    sampled = model.pi_sample(mean, eps, cfg.min_std, cfg.policy_noise_clip)
    return jnp.where(explore, sampled, mean)


policy_action = jax.jit(_policy_action, static_argnames="cfg")


def act_policy(
    state: FOWMState, cfg: FOWMConfig, obs, track_id=None, source_id=None, explore: bool = True
) -> tuple[FOWMState, jax.Array]:
    """Act from the policy alone ([F] `mpc: false`): pi(z) plus clipped min_std noise when
    exploring. (E, D) observations -> (E, A) actions in [-1, 1]."""
    obs_dim, _ = dims(state, cfg)
    obs, task = _obs_and_task(cfg, obs_dim, obs, track_id, source_id)
    key, k_pi = jax.random.split(state.key)
    action = policy_action(state.params, cfg, obs, task, jnp.bool_(explore), k_pi)
    return state._replace(key=key), action


def save(path: str | Path, state: FOWMState, cfg: FOWMConfig, extra: dict | None = None) -> None:
    """Checkpoint config, dims, params, targets, both optimiser states, key and counter."""
    checkpoint.save_agent(path, state, cfg, CHECKPOINT_FORMAT, dims(state, cfg), extra)


def load(path: str | Path) -> tuple[FOWMState, FOWMConfig]:
    """Inverse of `save`; training resumed from it continues bit-identically (tested)."""
    return checkpoint.load_agent(path, CHECKPOINT_FORMAT, FOWMConfig, init)
