"""IQL agent as pure functions over an explicit state: `init`, `update`, `update_many`, `act`,
`save`, `load` (mirrors pia.sac.agent; reference/iql.md "API").

One gradient step in the official order (`learner._update_jit`, reference/iql.md):
1. V on the target critic:  L_V = mean L2_tau(min(Q'1, Q'2)(s, a) - V(s));
2. actor on the target critic and the *new* V:  L_pi = -mean(w log pi(a|s)),
   w = min(exp(beta (min Q'(s, a) - V_new(s))), 100);
3. critic on the new V:  L_Q = mean((Q1 - y)^2 + (Q2 - y)^2),  y = r + gamma (1 - d) V_new(s');
4. Polyak target critic with tau.
Batches are the store's 1-step TransitionSampler dicts (n_step=1, gamma=cfg.gamma), so
`discount` = gamma (1 - terminated).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from pia import checkpoint
from pia.arrays import finite
from pia.iql import losses, nets
from pia.iql.config import IQLConfig

BATCH_KEYS = ("obs", "action", "reward", "next_obs", "discount")
"""obs (B, O), action (B, A) in [-1, 1], reward (B,), next_obs (B, O), discount (B,) =
gamma (1 - terminated): TransitionSampler(datasets, n_step=1, gamma=cfg.gamma)."""
CHECKPOINT_FORMAT = "pia.iql.state/1"
TRACES = {"update": 0, "update_many": 0}
"""Times the jitted updates were traced; tests check one compilation per configuration."""


class IQLState(NamedTuple):
    actor: dict  # {"mlp": MLP, "log_std": (A,)}
    critic: nets.MLP  # stacked (2, ...)
    target_critic: nets.MLP  # Polyak copy of critic
    value: nets.MLP
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    value_opt: optax.OptState
    key: jax.Array  # (2,) uint32 raw PRNG key (acting noise)
    step: jax.Array  # () int32 updates done


def _optimisers(cfg: IQLConfig) -> tuple[optax.GradientTransformation, ...]:
    """Adam (optax defaults = torch/flax: b1 0.9, b2 0.999, eps 1e-8), no clipping; the actor's
    lr follows a cosine decay to 0 over `num_updates` (official offline default)."""
    actor_lr = cfg.actor_lr
    if cfg.actor_lr_schedule == "cosine":
        actor_lr = optax.cosine_decay_schedule(cfg.actor_lr, cfg.num_updates)
    return optax.adam(actor_lr), optax.adam(cfg.critic_lr), optax.adam(cfg.value_lr)


def init(key: jax.Array, cfg: IQLConfig, obs_dim: int, act_dim: int) -> IQLState:
    """Fresh state from a raw (2,) uint32 key; the target critic starts as an exact copy."""
    key, k_actor, k_critic, k_value = jax.random.split(key, 4)
    actor = nets.init_actor(k_actor, obs_dim, act_dim, cfg.hidden)
    critic = nets.init_critic(k_critic, obs_dim, act_dim, cfg.hidden)
    value = nets.init_value(k_value, obs_dim, cfg.hidden)
    tx_actor, tx_critic, tx_value = _optimisers(cfg)
    return IQLState(
        actor=actor,
        critic=critic,
        target_critic=jax.tree_util.tree_map(jnp.copy, critic),
        value=value,
        actor_opt=tx_actor.init(actor),
        critic_opt=tx_critic.init(critic),
        value_opt=tx_value.init(value),
        key=key,
        step=jnp.int32(0),
    )


def dims(state: IQLState) -> tuple[int, int]:
    """(obs_dim, act_dim) read off the parameter shapes."""
    return int(state.value[0]["w"].shape[0]), int(state.actor["log_std"].shape[0])


def value_loss(value_params, target_critic, batch, expectile: float):
    """L_V = mean L2_tau(min_j Q'_j(s, a) - V(s)) on the dataset actions."""
    q = jnp.min(nets.critic(target_critic, batch["obs"], batch["action"]), axis=0)  # (B,)
    v = nets.value(value_params, batch["obs"])  # (B,)
    return jnp.mean(losses.expectile_loss(jax.lax.stop_gradient(q) - v, expectile)), v


def actor_loss(actor_params, weights, batch, cfg: IQLConfig):
    """L_pi = -mean(w log pi(a|s)), w fixed (AWR)."""
    mean, log_std = nets.actor(actor_params, batch["obs"], cfg.log_std_min, cfg.log_std_max)
    log_prob = losses.gaussian_log_prob(batch["action"], mean, log_std)  # (B,)
    return -jnp.mean(weights * log_prob), log_prob


def critic_loss(critic_params, batch, target):
    """L_Q = mean over the batch of (Q1 - y)^2 + (Q2 - y)^2 (no 1/2)."""
    q = nets.critic(critic_params, batch["obs"], batch["action"])  # (2, B)
    return jnp.mean(jnp.sum((q - target[None]) ** 2, axis=0)), q


def _update(state: IQLState, cfg: IQLConfig, batch: dict) -> tuple[IQLState, dict]:
    tx_actor, tx_critic, tx_value = _optimisers(cfg)

    # 1. V by expectile regression on the target critic.
    (loss_v, v), g_v = jax.value_and_grad(value_loss, has_aux=True)(
        state.value, state.target_critic, batch, cfg.expectile
    )
    upd, value_opt = tx_value.update(g_v, state.value_opt, state.value)
    value = optax.apply_updates(state.value, upd)

    # 2. Actor by AWR: target-critic Q, the updated V.
    q_t = jnp.min(nets.critic(state.target_critic, batch["obs"], batch["action"]), axis=0)
    v_new = nets.value(value, batch["obs"])
    adv = q_t - v_new  # (B,)
    weights = losses.awr_weights(q_t, v_new, cfg.temperature, cfg.max_weight)
    (loss_pi, _), g_pi = jax.value_and_grad(actor_loss, has_aux=True)(
        state.actor, weights, batch, cfg
    )
    upd, actor_opt = tx_actor.update(g_pi, state.actor_opt, state.actor)
    actor = optax.apply_updates(state.actor, upd)

    # 3. Critic on y = r + discount V_new(s').
    target = losses.q_target(
        batch["reward"], batch["discount"], nets.value(value, batch["next_obs"])
    )
    (loss_q, q), g_q = jax.value_and_grad(critic_loss, has_aux=True)(state.critic, batch, target)
    upd, critic_opt = tx_critic.update(g_q, state.critic_opt, state.critic)
    critic = optax.apply_updates(state.critic, upd)

    # 4. Polyak target critic.
    target_critic = optax.incremental_update(critic, state.target_critic, cfg.tau)

    new_state = IQLState(
        actor=actor,
        critic=critic,
        target_critic=target_critic,
        value=value,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        value_opt=value_opt,
        key=state.key,
        step=state.step + 1,
    )
    metrics = {
        "iql/value_loss": loss_v,
        "iql/actor_loss": loss_pi,
        "iql/critic_loss": loss_q,
        "iql/v_mean": jnp.mean(v),
        "iql/q_mean": jnp.mean(q),
        "iql/adv_mean": jnp.mean(adv),
        "iql/weight_mean": jnp.mean(weights),
        "iql/weight_capped_frac": jnp.mean(weights >= cfg.max_weight),
        "iql/target_mean": jnp.mean(target),
        "iql/log_std_mean": jnp.mean(actor["log_std"]),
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


def check_batch(batch: dict, cfg: IQLConfig, obs_dim: int, act_dim: int, lead=()) -> dict:
    """Validate fields, shapes, finiteness and the 1-step discount; cast to float32 and clip
    actions to +-(1 - action_clip_eps) (official dataset loader). `lead` = (K,) for stacks."""
    missing = [k for k in BATCH_KEYS if k not in batch]
    if missing:
        raise ValueError(f"batch is missing {missing} (needs {BATCH_KEYS})")
    n = len(lead)
    B = np.shape(batch["obs"])[n] if np.ndim(batch["obs"]) == n + 2 else -1
    want = {
        "obs": (*lead, B, obs_dim),
        "action": (*lead, B, act_dim),
        "reward": (*lead, B),
        "next_obs": (*lead, B, obs_dim),
        "discount": (*lead, B),
    }
    out = {k: finite(f"batch field {k!r}", batch[k], shape) for k, shape in want.items()}
    d = out["discount"]
    if not np.all(np.isclose(d, 0.0) | np.isclose(d, cfg.gamma, rtol=0, atol=1e-6)):
        raise ValueError(
            f"batch discount must be gamma (1 - terminated) with gamma={cfg.gamma}, got values "
            f"{np.unique(d)[:5]}: use TransitionSampler(..., n_step=1, gamma=cfg.gamma)"
        )
    lim = 1.0 - cfg.action_clip_eps
    out["action"] = np.clip(out["action"], -lim, lim)
    return out


def update(state: IQLState, cfg: IQLConfig, batch: dict) -> tuple[IQLState, dict]:
    """One gradient step on a checked batch of `BATCH_KEYS` (leading axis B)."""
    obs_dim, act_dim = dims(state)
    return update_jit(state, cfg, check_batch(batch, cfg, obs_dim, act_dim))


def update_many(state: IQLState, cfg: IQLConfig, batches: dict) -> tuple[IQLState, dict]:
    """K steps in one call, `lax.scan` over batches stacked (K, B, ...); equal to K calls of
    `update` in order (tested); metrics are means over the K steps."""
    obs_dim, act_dim = dims(state)
    K = np.shape(batches["obs"])[0] if np.ndim(batches["obs"]) == 3 else -1
    return update_many_jit(state, cfg, check_batch(batches, cfg, obs_dim, act_dim, lead=(K,)))


def _act(actor_params, obs, key, cfg: IQLConfig, deterministic: bool):
    mean, log_std = nets.actor(actor_params, obs, cfg.log_std_min, cfg.log_std_max)
    if deterministic:
        return mean
    sample = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return jnp.clip(sample, -1.0, 1.0)  # official `sample_actions` clips


act_jit = jax.jit(_act, static_argnames=("cfg", "deterministic"))


def act(
    state: IQLState, cfg: IQLConfig, obs, deterministic: bool = True
) -> tuple[IQLState, jax.Array]:
    """obs (E, O) -> (state with key advanced, action (E, A) in [-1, 1]): the mean tanh(mu(s))
    when deterministic (official evaluation, temperature 0), else a clipped Gaussian sample."""
    obs_dim, _ = dims(state)
    obs = np.asarray(obs, np.float32)
    if obs.ndim != 2 or obs.shape[1] != obs_dim or not np.all(np.isfinite(obs)):
        raise ValueError(f"obs must be finite (E, {obs_dim}), got {obs.shape}")
    key, sub = jax.random.split(state.key)
    return state._replace(key=key), act_jit(state.actor, obs, sub, cfg, deterministic)


def save(path: str | Path, state: IQLState, cfg: IQLConfig, extra: dict | None = None) -> None:
    """Checkpoint (pia.checkpoint: JSON sidecar + npz) of config, dims and the whole state."""
    checkpoint.save_agent(path, state, cfg, CHECKPOINT_FORMAT, dims(state), extra)


def load(path: str | Path) -> tuple[IQLState, IQLConfig]:
    """Inverse of `save`; training resumed from it continues bit-identically (tested)."""
    return checkpoint.load_agent(path, CHECKPOINT_FORMAT, IQLConfig, init)
