"""Seeded generator of golden/iql/: IQL network outputs and one full update.

Writes, with the `tiny` preset widened to two hidden layers of 32 and seed 0:
- golden/iql/params.{npz,json}: the initial IQLState (pia.checkpoint format), so a port can
  load the very same weights and Adam states;
- golden/iql/outputs.{npz,json}: fixed inputs (observations, actions, a batch, the N(0, 1)
  noise of a stochastic action, as arrays, not keys) and the outputs of V, Q1/Q2, the actor
  (mean, log-std, sampled action), and one `update` (its metrics and the updated V, critic
  and actor parameters), with a JSON sidecar of provenance and tolerances.
Usage: python reference/golden_iql.py --regen
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pia import golden
from pia.iql import agent, config, nets

OUT = Path(__file__).resolve().parents[1] / "golden" / "iql"
SEED, OBS_DIM, ACT_DIM, BATCH = 0, 5, 2, 6
_MLP = {"unit": "value", "reason": "float32 ReLU MLP, reassociation only"}
TOLERANCES = {
    "v": {"atol": 1e-5, **_MLP},
    "q": {"atol": 1e-5, **_MLP},
    "actor_mean": {"atol": 1e-6, "unit": "action in (-1, 1)", "reason": "float32 MLP + tanh"},
    "actor_log_std": {"atol": 0.0, "unit": "log action", "reason": "a clipped parameter"},
    "actor_sample": {"atol": 1e-6, "unit": "action in [-1, 1]", "reason": "stored noise"},
    "update_value_loss": {"atol": 1e-5, "unit": "value^2", "reason": "batch mean"},
    "update_actor_loss": {"atol": 1e-5, "unit": "nat", "reason": "weighted log-prob mean"},
    "update_critic_loss": {"atol": 1e-5, "unit": "value^2", "reason": "batch mean"},
    "update_target_mean": {"atol": 1e-5, "unit": "value", "reason": "r + discount V(s')"},
    "update_value_params": {"atol": 1e-6, "unit": "weight", "reason": "one Adam step"},
    "update_critic_params": {"atol": 1e-6, "unit": "weight", "reason": "one Adam step"},
    "update_actor_params": {"atol": 1e-6, "unit": "weight", "reason": "one Adam step"},
}


def golden_config() -> config.IQLConfig:
    return config.preset("tiny", hidden=(32, 32))


def golden_state(cfg: config.IQLConfig) -> agent.IQLState:
    return agent.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)


def golden_inputs(cfg: config.IQLConfig) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(SEED)
    term = rng.random(BATCH) < 0.3
    return {
        "obs": rng.normal(size=(BATCH, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (BATCH, ACT_DIM)).astype(np.float32),
        "eps": rng.normal(size=(BATCH, ACT_DIM)).astype(np.float32),
        "batch_reward": rng.normal(size=BATCH).astype(np.float32),
        "batch_next_obs": rng.normal(size=(BATCH, OBS_DIM)).astype(np.float32),
        "batch_discount": np.where(term, 0.0, cfg.gamma).astype(np.float32),
    }


def compute_outputs(state: agent.IQLState, cfg, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from a state and inputs (also used by the test)."""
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
        "update_value_params": golden.flat(new.value),
        "update_critic_params": golden.flat(new.critic),
        "update_actor_params": golden.flat(new.actor),
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build() -> golden.AgentGolden:
    """The seeded state, inputs and outputs that `--regen` writes."""
    cfg = golden_config()
    state = golden_state(cfg)
    inputs = golden_inputs(cfg)
    return golden.AgentGolden(
        state=state,
        config=cfg,
        inputs=inputs,
        outputs=compute_outputs(state, cfg, inputs),
        tolerances=TOLERANCES,
        seed=SEED,
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        note="update_*_params are the updated parameters flattened in pytree-leaf order",
    )


if __name__ == "__main__":
    golden.regen_main(OUT, "reference/golden_iql.py", __doc__, build)
