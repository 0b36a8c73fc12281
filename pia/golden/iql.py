"""Golden set `iql`: IQL network outputs and one full update.

With the `tiny` preset widened to two hidden layers of 32 and seed 0:
- golden/iql/params.npz: the initial IQLState, so a port can load the very same weights and
  Adam states;
- golden/iql/outputs.npz: fixed inputs (observations, actions, a batch, the N(0, 1) noise of
  a stochastic action, as arrays, not keys) and the outputs of V, Q1/Q2, the actor (mean,
  log-std, sampled action), and one `update` (its metrics and the updated V, critic and
  actor parameters).
"""

from __future__ import annotations

import numpy as np

from pia.golden.agents import agent_files, flat, tol, transition_inputs
from pia.iql.config import IQLConfig as CONFIG

SEED, OBS_DIM, ACT_DIM, BATCH = 0, 5, 2, 6
_MLP = "float32 ReLU MLP, reassociation only"
TOLERANCES = {
    "v": tol(1e-5, "value", _MLP),
    "q": tol(1e-5, "value", _MLP),
    "actor_mean": tol(1e-6, "action in (-1, 1)", "float32 MLP + tanh"),
    "actor_log_std": tol(0.0, "log action", "a clipped parameter"),
    "actor_sample": tol(1e-6, "action in [-1, 1]", "stored noise"),
    "update_value_loss": tol(1e-5, "value^2", "batch mean"),
    "update_actor_loss": tol(1e-5, "nat", "weighted log-prob mean"),
    "update_critic_loss": tol(1e-5, "value^2", "batch mean"),
    "update_target_mean": tol(1e-5, "value", "r + discount V(s')"),
    "update_value_params": tol(1e-6, "weight", "one Adam step"),
    "update_critic_params": tol(1e-6, "weight", "one Adam step"),
    "update_actor_params": tol(1e-6, "weight", "one Adam step"),
}


def golden_config() -> CONFIG:
    from pia.iql import config

    return config.preset("tiny", hidden=(32, 32))


def golden_state(cfg: CONFIG):
    import jax

    from pia.iql import agent

    return agent.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)


def golden_inputs(cfg: CONFIG) -> dict[str, np.ndarray]:
    return transition_inputs(SEED, BATCH, OBS_DIM, ACT_DIM, cfg.gamma)


def compute_outputs(state, cfg: CONFIG, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from a state and inputs (also used by the test)."""
    import jax
    import jax.numpy as jnp

    from pia.iql import agent, nets

    mean, log_std = nets.actor(state.actor, x["obs"], cfg.log_std_min, cfg.log_std_max)
    batch = {
        "obs": x["obs"],
        "action": x["action"],
        "reward": x["batch_reward"],
        "next_obs": x["batch_next_obs"],
        "discount": x["batch_discount"],
    }
    new, m = agent.update(jax.tree_util.tree_map(jnp.copy, state), cfg, batch)
    values = {
        "v": nets.value(state.value, x["obs"]),
        "q": nets.critic(state.critic, x["obs"], x["action"]),
        "actor_mean": mean,
        "actor_log_std": log_std,
        "actor_sample": jnp.clip(mean + jnp.exp(log_std) * x["eps"], -1.0, 1.0),
        "update_value_loss": m["iql/value_loss"],
        "update_actor_loss": m["iql/actor_loss"],
        "update_critic_loss": m["iql/critic_loss"],
        "update_target_mean": m["iql/target_mean"],
        "update_value_params": flat(new.value),
        "update_critic_params": flat(new.critic),
        "update_actor_params": flat(new.actor),
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build():
    return agent_files(
        "iql",
        what="IQL (tiny, hidden 32x32) V, Q1/Q2 and actor outputs, a sample from stored "
        "N(0, 1) noise, and one update on a stored batch.",
        note="update_*_params are the updated parameters flattened in pytree-leaf order",
    )
