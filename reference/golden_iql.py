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

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pia import checkpoint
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


def _flat(tree) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(tree)])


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
        "update_value_params": _flat(new.value),
        "update_critic_params": _flat(new.critic),
        "update_actor_params": _flat(new.actor),
    }
    return {k: np.asarray(v) for k, v in values.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--regen", action="store_true", help="overwrite golden/iql/")
    args = ap.parse_args()
    if not args.regen and (OUT / "outputs.npz").exists():
        sys.exit(f"{OUT} exists; pass --regen to overwrite")
    cfg = golden_config()
    state = golden_state(cfg)
    inputs = golden_inputs(cfg)
    outputs = compute_outputs(state, cfg, inputs)
    provenance = {
        "generator": "reference/golden_iql.py",
        "commit": checkpoint.git_commit(Path(__file__).parent),
        "seed": SEED,
        "config": cfg.to_dict(),
        "obs_dim": OBS_DIM,
        "act_dim": ACT_DIM,
        "note": "update_*_params are the updated parameters flattened in pytree-leaf order",
    }
    checkpoint.save(OUT / "params", state, provenance)
    np.savez(OUT / "outputs.npz", **{f"in/{k}": v for k, v in inputs.items()}, **outputs)
    sidecar = {
        **provenance,
        "versions": checkpoint.versions(),
        "inputs": sorted(inputs),
        "tolerances": TOLERANCES,
    }
    (OUT / "outputs.json").write_text(json.dumps(sidecar, indent=2, sort_keys=True) + "\n")
    print(f"wrote {OUT}: {', '.join(sorted(outputs))}")


if __name__ == "__main__":
    main()
