"""TD-MPC2 agent: explicit state, `init`, `act` (MPPI over a batch of envs), `update` (jitted;
`update_with_noise` takes its random draws as arrays, pia/tdmpc2/update_noise.py).

State is a NamedTuple of arrays (params, target Qs, optimiser states, RNG key, running value
scale S, update counter), so it checkpoints to npz and jits without closures. The batch is the
store's SequenceSampler dict (reference/interfaces.md), batch-major; it is made time-major here.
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
from pia.tdmpc2 import losses
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import TDMPC2Config
from pia.tdmpc2.planner import PlanOutput, plan
from pia.tdmpc2.update_noise import UpdateNoise, draw_update_noise, next_key
from pia.tdmpc2.update_noise import shapes as update_noise_shapes

TRACES = {"update": 0, "update_with_noise": 0, "policy": 0}
"""Times `update`, `update_with_noise` and `policy_action` were traced; tests check one
compilation per configuration."""
CHECKPOINT_FORMAT = "pia.tdmpc2.state/1"
SATURATED = 0.95
"""|a| above which a policy-prior action counts as saturated (`train/pi_saturation`)."""


class TDMPC2State(NamedTuple):
    params: dict  # world model {encoder, dynamics, reward, q, pi}
    target_q: list  # Polyak copy of params["q"] (K stacked)
    wm_opt: optax.OptState  # Adam over encoder, dynamics, reward, q
    pi_opt: optax.OptState  # Adam over pi
    key: jax.Array  # (2,) uint32 PRNG key
    scale: jax.Array  # () running P95 - P5 value scale S
    step: jax.Array  # () int32 updates done


def _split(params: dict) -> tuple[dict, list]:
    return {k: v for k, v in params.items() if k != "pi"}, params["pi"]


def _optimisers(cfg: TDMPC2Config) -> tuple[optax.GradientTransformation, ...]:
    """World model: global clip 20 then Adam with the encoder's own lr; policy: clip, Adam eps
    1e-5 ([T] `__init__`)."""
    labels = {
        "encoder": "encoder",
        "dynamics": "rest",
        "reward": "rest",
        "q": "rest",
        "termination": "rest",
    }
    wm_tx = optax.chain(
        optax.clip_by_global_norm(cfg.grad_clip_norm),
        optax.multi_transform(
            {"encoder": optax.adam(cfg.enc_lr), "rest": optax.adam(cfg.lr)},
            lambda tree: {
                k: jax.tree_util.tree_map(lambda _, k=k: labels[k], v) for k, v in tree.items()
            },
        ),
    )
    pi_tx = optax.chain(optax.clip_by_global_norm(cfg.grad_clip_norm), optax.adam(cfg.lr, eps=1e-5))
    return wm_tx, pi_tx


def init(key: jax.Array, cfg: TDMPC2Config, obs_dim: int, act_dim: int) -> TDMPC2State:
    """Fresh agent state; `key` is a raw (2,) uint32 key (jax.random.PRNGKey(seed))."""
    k_params, k_state = jax.random.split(key)
    return initial_state(wm.init(k_params, cfg, obs_dim, act_dim), cfg, k_state)


def initial_state(params: dict, cfg: TDMPC2Config, key: jax.Array) -> TDMPC2State:
    """The state of fresh training from world-model `params`: target Qs = params["q"], Adam
    moments 0 and counts 0, value scale S = 1, step 0, state key `key` (what `init` builds
    from its own parameters; the update golden builds it from golden/tdmpc2/params.npz)."""
    wm_params, pi_params = _split(params)
    wm_tx, pi_tx = _optimisers(cfg)
    return TDMPC2State(
        params=params,
        target_q=jax.tree_util.tree_map(jnp.copy, params["q"]),
        wm_opt=wm_tx.init(wm_params),
        pi_opt=pi_tx.init(pi_params),
        key=key,
        scale=jnp.float32(1.0),
        step=jnp.int32(0),
    )


def dims(state: TDMPC2State, cfg: TDMPC2Config) -> tuple[int, int]:
    """(obs_dim, act_dim) read off the parameter shapes."""
    obs_dim = state.params["encoder"][0]["w"].shape[0] - cfg.task_dim
    act_dim = state.params["pi"][-1]["w"].shape[1] // 2
    return obs_dim, act_dim


def _update(state: TDMPC2State, cfg: TDMPC2Config, batch: dict) -> tuple[TDMPC2State, dict]:
    """One update drawing its noise from the state key (seeds.py vmaps this)."""
    TRACES["update"] += 1
    noise = draw_update_noise(state.key, cfg, batch["obs"].shape[0], batch["action"].shape[-1])
    return _apply(state, cfg, batch, noise)


def _update_with_noise(
    state: TDMPC2State, cfg: TDMPC2Config, batch: dict, noise: UpdateNoise
) -> tuple[TDMPC2State, dict]:
    TRACES["update_with_noise"] += 1
    return _apply(state, cfg, batch, noise)


def _apply(
    state: TDMPC2State, cfg: TDMPC2Config, batch: dict, noise: UpdateNoise
) -> tuple[TDMPC2State, dict]:
    """The update given its noise (update_noise.UpdateNoise: every random number as arrays).

    The state key only advances (`update_noise.next_key`); nothing here draws from it."""
    obs = jnp.swapaxes(batch["obs"], 0, 1)  # (H+1, B, D)
    action = jnp.swapaxes(batch["action"], 0, 1)  # (H, B, A)
    reward = jnp.swapaxes(batch["reward"], 0, 1)  # (H, B)
    terminated = jnp.swapaxes(batch["terminated"], 0, 1)  # (H, B)
    task = wm.task_vector(cfg, batch["track_id"], batch["source_id"])  # (B, T)
    key = next_key(state.key)
    params = state.params
    vmin, vmax = cfg.vmin, cfg.vmax

    # 1. TD targets (no gradient): online encoder, target Qs without dropout, min of 2 random.
    next_z = jax.lax.stop_gradient(wm.encode(params, cfg, obs[1:], task))  # (H, B, L)
    next_a, _ = wm.pi_with_noise(params, cfg, next_z, task, noise.next_eps)
    target_pair = wm.select_members(state.target_q, noise.target_pair)
    target_q = wm.Q_values(wm.Q(target_pair, cfg, next_z, next_a, task), cfg)  # (2, H, B)
    next_q = jnp.min(target_q, axis=0)
    td = jax.lax.stop_gradient(losses.td_target(reward, terminated, next_q, cfg.discount))

    # 2-3. Latent rollout through the whole horizon and the world-model losses.
    def wm_loss(wm_params):
        p = {**wm_params, "pi": params["pi"]}
        z0 = wm.encode(p, cfg, obs[0], task)  # (B, L)

        def roll(z, a):
            z = wm.next(p, cfg, z, a, task)
            return z, z

        _, zs = jax.lax.scan(roll, z0, action)  # (H, B, L) = z_1..z_H
        z_in = jnp.concatenate([z0[None], zs[:-1]], axis=0)  # (H, B, L) = z_0..z_{H-1}
        cons = losses.consistency_loss(zs, next_z, cfg.rho)
        rew = losses.reward_loss(wm.reward(p, cfg, z_in, action, task), reward, cfg.rho, vmin, vmax)
        q_logits = wm.Q(p["q"], cfg, z_in, action, task, keep=noise.q_keep)  # (K,H,B,bins)
        val = losses.value_loss(q_logits, td, cfg.rho, vmin, vmax)
        total = cfg.consistency_coef * cons + cfg.reward_coef * rew + cfg.value_coef * val
        term = jnp.float32(0.0)
        if cfg.episodic:  # [T]: unweighted BCE over the H predicted latents z_1..z_H
            z_term = jax.lax.stop_gradient(zs) if cfg.termination_detach else zs
            term = losses.termination_loss(wm.termination_logit(p, cfg, z_term, task), terminated)
            total = total + cfg.termination_coef * term
        latents = jnp.concatenate([z0[None], zs], axis=0)  # (H+1, B, L)
        return total, (cons, rew, val, term, latents)

    wm_params, pi_params = _split(params)
    wm_tx, pi_tx = _optimisers(cfg)
    (wm_total, (cons, rew, val, term, latents)), wm_grads = jax.value_and_grad(
        wm_loss, has_aux=True
    )(wm_params)
    updates, wm_opt = wm_tx.update(wm_grads, state.wm_opt, wm_params)
    wm_params = optax.apply_updates(wm_params, updates)

    # 5. Policy prior on stopped latents, against the *updated* Qs (dropout on, as [T]).
    latents = jax.lax.stop_gradient(latents)
    q_pair = jax.lax.stop_gradient(wm.select_members(wm_params["q"], noise.pi_pair))

    def pi_loss(pi_p):
        p = {**wm_params, "pi": pi_p}
        a, info = wm.pi_with_noise(p, cfg, latents, task, noise.pi_eps)
        qs = wm.Q_values(wm.Q(q_pair, cfg, latents, a, task, keep=noise.pi_q_keep), cfg)
        q = jnp.mean(qs, axis=0)  # (H+1, B)
        scale = losses.update_scale(state.scale, jax.lax.stop_gradient(q[0]), cfg.scale_tau)
        scale = jax.lax.stop_gradient(scale)
        entropy = info.entropy(cfg.entropy_form)  # (H+1, B)
        loss = losses.policy_loss(q, entropy, scale, cfg.entropy_coef, cfg.rho)
        bc = jnp.float32(0.0)
        if cfg.bc_coef > 0:  # the H latents z_0..z_{H-1} that have a data action
            bc = losses.bc_loss(jnp.tanh(info.mean[:-1]), action, cfg.rho)
            loss = loss + cfg.bc_coef * bc
        return loss, (scale, jnp.mean(q), a, info, bc)

    (pi_total, (scale, q_mean, pi_a, pi_info, pi_bc)), pi_grads = jax.value_and_grad(
        pi_loss, has_aux=True
    )(pi_params)
    updates, pi_opt = pi_tx.update(pi_grads, state.pi_opt, pi_params)
    pi_params = optax.apply_updates(pi_params, updates)

    # 6. Polyak update of the target Qs.
    target = jax.tree_util.tree_map(
        lambda t, o: t + cfg.tau * (o - t), state.target_q, wm_params["q"]
    )
    new_state = TDMPC2State(
        params={**wm_params, "pi": pi_params},
        target_q=target,
        wm_opt=wm_opt,
        pi_opt=pi_opt,
        key=key,
        scale=scale,
        step=state.step + 1,
    )
    metrics = {
        "train/consistency_loss": cons,
        "train/reward_loss": rew,
        "train/value_loss": val,
        "train/wm_loss": wm_total,
        "train/pi_loss": pi_total,
        "train/pi_scaled_entropy": jnp.mean(pi_info.scaled_entropy),
        "train/pi_entropy": -jnp.mean(pi_info.log_prob),
        "train/pi_log_std": jnp.mean(pi_info.log_std),
        "train/pi_saturation": jnp.mean(jnp.abs(pi_a) > SATURATED),
        # per action dimension: bang-bang pedals can be right where bang-bang steering is not
        **{
            f"train/pi_saturation_a{i}": jnp.mean(jnp.abs(pi_a[..., i]) > SATURATED)
            for i in range(pi_a.shape[-1])
        },
        "train/pi_q_mean": q_mean,
        "train/pi_bc_loss": pi_bc,
        "train/value_scale": scale,
        "train/td_target_mean": jnp.mean(td),
        "train/wm_grad_norm": optax.tree.norm(wm_grads),
        "train/termination_loss": term,
        "train/pi_grad_norm": optax.tree.norm(pi_grads),
    }
    return new_state, metrics


update_jit = jax.jit(_update, static_argnames="cfg", donate_argnames="state")
update_with_noise_jit = jax.jit(_update_with_noise, static_argnames="cfg", donate_argnames="state")


def check_batch(batch: dict, cfg: TDMPC2Config, obs_dim: int, act_dim: int) -> dict:
    """Validate a SequenceSampler batch and cast it: clear errors instead of silent garbage."""
    required = ("obs", "action", "reward", "terminated", "track_id", "source_id")
    missing = [k for k in required if k not in batch]
    if missing:
        raise ValueError(f"batch is missing {missing}")
    B = np.shape(batch["obs"])[0] if np.ndim(batch["obs"]) == 3 else -1
    H = cfg.horizon
    return {
        "obs": finite("obs", batch["obs"], (B, H + 1, obs_dim)),
        "action": np.clip(finite("action", batch["action"], (B, H, act_dim)), -1.0, 1.0),
        "reward": finite("reward", batch["reward"], (B, H)),
        "terminated": finite("terminated", batch["terminated"], (B, H)),
        "track_id": int_ids("track_id", batch["track_id"], cfg.num_tracks, (B,)),
        "source_id": int_ids("source_id", batch["source_id"], cfg.num_sources, (B,)),
    }


def update(state: TDMPC2State, cfg: TDMPC2Config, batch: dict) -> tuple[TDMPC2State, dict]:
    """One gradient step on a batch-major sequence batch: obs (B, H+1, D), action (B, H, A) in
    [-1, 1], reward (B, H), terminated (B, H), track_id (B,), source_id (B,).

    The input state is donated (its buffers are reused): keep only the returned one.
    """
    obs_dim, act_dim = dims(state, cfg)
    return update_jit(state, cfg, check_batch(batch, cfg, obs_dim, act_dim))


def check_noise(noise: UpdateNoise, cfg: TDMPC2Config, batch_size: int, act_dim: int):
    """Validate an UpdateNoise (shapes, dtypes, finite N(0, 1) draws, pairs of two distinct
    Q indices) and cast it: float32 eps, bool masks, int32 pairs."""
    want = update_noise_shapes(cfg, batch_size, act_dim)
    out = {}
    for name in UpdateNoise._fields:
        x = np.asarray(getattr(noise, name))
        if x.shape != want[name]:
            raise ValueError(f"update noise {name!r} has shape {x.shape}, expected {want[name]}")
        if name.endswith("_eps"):
            out[name] = finite(f"update noise {name}", x, want[name])
        elif name.endswith("_keep"):
            if x.dtype != bool:
                raise ValueError(f"update noise {name!r} must be bool, got {x.dtype}")
            out[name] = x
        else:
            pair = int_ids(f"update noise {name}", x, cfg.num_q, (2,))
            if pair[0] == pair[1]:
                raise ValueError(f"update noise {name!r} must name two distinct Qs, got {pair}")
            out[name] = pair
    return UpdateNoise(**out)


def update_with_noise(
    state: TDMPC2State, cfg: TDMPC2Config, batch: dict, noise: UpdateNoise
) -> tuple[TDMPC2State, dict]:
    """`update` with its every random number given (`UpdateNoise`, `draw_update_noise`):
    update(state, cfg, batch) is update_with_noise(state, cfg, batch,
    draw_update_noise(state.key, cfg, B, A)), the same code on the same draws, equal to
    float32 rounding (two XLA programs: pia/tdmpc2/update_noise.py); the state key advances
    the same. A port checks its update on the stored noise (golden/tdmpc2/outputs.npz,
    `in/update_noise_*`, `in/batch_*`).

    The input state is donated (its buffers are reused): keep only the returned one.
    """
    obs_dim, act_dim = dims(state, cfg)
    batch = check_batch(batch, cfg, obs_dim, act_dim)
    noise = check_noise(noise, cfg, batch["obs"].shape[0], act_dim)
    return update_with_noise_jit(state, cfg, batch, noise)


def _obs_and_task(cfg: TDMPC2Config, obs_dim: int, obs, track_id, source_id):
    """Checked (E, D) float32 observations and their (E, task_dim) conditioning vectors."""
    obs = np.asarray(obs, np.float32)
    E = obs.shape[0] if obs.ndim == 2 else -1
    obs = finite("obs", obs, (E, obs_dim))
    task = wm.task_vector(
        cfg,
        int_ids("track_id", track_id, cfg.num_tracks, (E,)),
        int_ids("source_id", source_id, cfg.num_sources, (E,)),
    )
    return obs, task


def act(
    state: TDMPC2State,
    cfg: TDMPC2Config,
    obs,
    track_id,
    source_id,
    prev_mean,
    is_first,
    explore: bool = True,
) -> tuple[TDMPC2State, PlanOutput]:
    """Plan for E environments at once; returns the state with its key advanced.

    Args:
        obs: (E, D); track_id, source_id: (E,) ints; prev_mean: (E, H, A) the `mean` of the last
        call (or `initial_mean`); is_first: (E,) bool, True at each env's episode start (resets
        its warm start); explore: add sigma_0 noise (training) or not (evaluation).
    Returns:
        (state, PlanOutput(action (E, A) in [-1, 1], mean, std, value)).
    """
    obs_dim, act_dim = dims(state, cfg)
    obs, task = _obs_and_task(cfg, obs_dim, obs, track_id, source_id)
    E = obs.shape[0]
    prev_mean = finite("prev_mean", prev_mean, (E, cfg.horizon, act_dim))
    is_first = np.asarray(is_first, bool).reshape(E)
    key, k_plan = jax.random.split(state.key)
    out = plan(state.params, cfg, obs, task, prev_mean, is_first, jnp.float32(explore), k_plan)
    return state._replace(key=key), out


def _policy_action(params, cfg, obs, task, explore, key):
    TRACES["policy"] += 1
    z = wm.encode(params, cfg, obs, task)
    sampled, info = wm.pi(params, cfg, z, task, key)
    return jnp.where(explore, sampled, jnp.tanh(info.mean))


policy_action = jax.jit(_policy_action, static_argnames="cfg")


def act_policy(
    state: TDMPC2State, cfg: TDMPC2Config, obs, track_id, source_id, explore: bool = True
) -> tuple[TDMPC2State, jax.Array]:
    """Act from the policy prior alone ([T] `mpc=false`): sampled when exploring, tanh(mu)
    otherwise. Much cheaper than `act`; (E, D) observations -> (E, A) actions in [-1, 1]."""
    obs_dim, _ = dims(state, cfg)
    obs, task = _obs_and_task(cfg, obs_dim, obs, track_id, source_id)
    key, k_pi = jax.random.split(state.key)
    action = policy_action(state.params, cfg, obs, task, jnp.bool_(explore), k_pi)
    return state._replace(key=key), action


def save(
    path: str | Path, state: TDMPC2State, cfg: TDMPC2Config, extra: dict | None = None
) -> None:
    """Checkpoint config, dims, params, optimiser states, RNG key and running scale."""
    checkpoint.save_agent(path, state, cfg, CHECKPOINT_FORMAT, dims(state, cfg), extra)


def load(path: str | Path) -> tuple[TDMPC2State, TDMPC2Config]:
    """Inverse of `save`; resuming from it continues bit-identically."""
    return checkpoint.load_agent(path, CHECKPOINT_FORMAT, TDMPC2Config, init)
