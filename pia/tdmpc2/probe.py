"""Probe diagnostics: does the learned Q rank actions, is the policy prior saturated, and
does the latent model predict the motion?

A run that fails from the standing start typically has a Q that ignores its first action
(every steering delta valued alike, or full lock above straight) under a prior that drives
bang-bang. These probes make that visible in metrics.jsonl while training runs: at a fixed set
of states (e.g. rest in the grid slot, states drawn once from the offline data) they evaluate
Q for four first actions, steering delta -1 / 0 / +1 with the throttle pressed and the brake
released, and `stop` (steering held, throttle released, brake pressed: does Q prefer standing
still at rest?), and the prior's deterministic action there. `dynamics_metrics` measures, on fixed
data transitions, whether the latent dynamics d(z_t, a_t) predict the next encoding
h(o_{t+1}) better than "nothing moves" (z_{t+1} = z_t). Measured on the CPU racing runs'
pretrained models (reference/pipeline.md, "The latent model's one-step error"), it is low
throughout (R^2 -0.2 to 0.7) and does not by itself predict which model drives from rest.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import TDMPC2Config

PROBE_STEER = (-1.0, 0.0, 1.0)
"""First-action steering deltas probed (action units: -1 = full rate to the right)."""
PROBE_NAMES = ("right", "straight", "left", "stop")
"""The probed first actions: the three steering deltas with the throttle pressed and the
brake released, then `stop` (steering held, throttle released, brake pressed)."""


def probe_actions(act_dim: int = 3) -> np.ndarray:
    """(4, A) actions [steer, throttle, brake]: each of PROBE_STEER at throttle +1, brake -1;
    then stop, [0, -1, +1] (delta actions: the pedals move towards released / pressed)."""
    if act_dim != 3:
        raise ValueError(f"probes assume the racing actions [steer, throttle, brake], A={act_dim}")
    go = [[s, 1.0, -1.0] for s in PROBE_STEER]
    return np.array([*go, [0.0, -1.0, 1.0]], np.float32)


def _q_and_prior(params, cfg, obs, task, actions):
    z = wm.encode(params, cfg, obs, task)  # (S, L)
    S, M = obs.shape[0], actions.shape[0]
    z_m = jnp.broadcast_to(z[:, None], (S, M, z.shape[-1]))  # (S, M, L)
    a_m = jnp.broadcast_to(actions[None], (S, M, actions.shape[-1]))  # (S, M, A)
    task_m = jnp.broadcast_to(task[:, None], (S, M, task.shape[-1]))
    q = jnp.mean(wm.Q_values(wm.Q(params["q"], cfg, z_m, a_m, task_m), cfg), axis=0)  # (S, M)
    prior, _ = wm.pi(params, cfg, z, task, None)  # (S, A) tanh(mu)
    return q, prior


q_and_prior = jax.jit(_q_and_prior, static_argnames="cfg")


def probe_metrics(params: dict, cfg: TDMPC2Config, name: str, obs, track_id, source_id) -> dict:
    """Namespaced floats for probe set `name`: obs (S, D), ids (S,).

    probe/<name>_q_<right|straight|left|stop>: mean Q (all heads) of each first action;
    probe/<name>_q_spread: mean over states of max - min over the three steering deltas;
    probe/<name>_straight_margin: mean of Q(straight) - max(Q(right), Q(left)) (> 0: straight
    ranked first, the true ranking from rest); probe/<name>_go_margin: mean of Q(straight) -
    Q(stop) (< 0 at rest: Q prefers standing still, the start of a low-speed stop);
    probe/<name>_prior_steer_abs: mean |steer| of the prior's tanh(mu).
    """
    obs = jnp.asarray(obs, jnp.float32)
    task = wm.task_vector(cfg, jnp.asarray(track_id, jnp.int32), jnp.asarray(source_id, jnp.int32))
    q, prior = q_and_prior(params, cfg, obs, task, jnp.asarray(probe_actions()))
    q, prior = np.asarray(q, np.float64), np.asarray(prior, np.float64)  # (S, 4), (S, A)
    out = {f"probe/{name}_q_{k}": float(q[:, i].mean()) for i, k in enumerate(PROBE_NAMES)}
    steer = q[:, :3]
    out[f"probe/{name}_q_spread"] = float((steer.max(axis=1) - steer.min(axis=1)).mean())
    out[f"probe/{name}_straight_margin"] = float((q[:, 1] - np.maximum(q[:, 0], q[:, 2])).mean())
    out[f"probe/{name}_go_margin"] = float((q[:, 1] - q[:, 3]).mean())
    out[f"probe/{name}_prior_steer_abs"] = float(np.abs(prior[:, 0]).mean())
    return out


def _dynamics_errors(params, cfg, obs, action, next_obs, task):
    z = wm.encode(params, cfg, obs, task)
    z_next = wm.encode(params, cfg, next_obs, task)
    pred = wm.next(params, cfg, z, action, task)
    return jnp.mean((pred - z_next) ** 2, axis=-1), jnp.mean((z - z_next) ** 2, axis=-1)


dynamics_errors = jax.jit(_dynamics_errors, static_argnames="cfg")


def dynamics_metrics(
    params: dict, cfg: TDMPC2Config, name: str, obs, action, next_obs, track_id, source_id
) -> dict:
    """Namespaced floats for transitions obs (S, D), action (S, A), next_obs (S, D), ids (S,):

    probe/<name>_dyn_mse: mean squared error of the one-step latent prediction,
    mean_s,l (d(z, a) - h(o'))^2 (the consistency loss of one step, unweighted);
    probe/<name>_dyn_r2: 1 - dyn_mse / the same error of predicting z' = z; 1 is a perfect
    model, 0 one no better than standing still, < 0 worse.
    """
    task = wm.task_vector(cfg, jnp.asarray(track_id, jnp.int32), jnp.asarray(source_id, jnp.int32))
    f32 = (jnp.asarray(x, jnp.float32) for x in (obs, action, next_obs))
    model, still = (np.asarray(e, np.float64) for e in dynamics_errors(params, cfg, *f32, task))
    mse, base = float(model.mean()), float(still.mean())
    return {f"probe/{name}_dyn_mse": mse, f"probe/{name}_dyn_r2": 1.0 - mse / max(base, 1e-30)}
