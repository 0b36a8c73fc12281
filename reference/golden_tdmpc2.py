"""Seeded generator of golden/tdmpc2/: world-model outputs and one full MPPI plan.

Writes, with the `tiny` preset and seed 0:
- golden/tdmpc2/params.{npz,json}: the initial parameters (pia.checkpoint format), so a port
  can load the very same weights;
- golden/tdmpc2/outputs.{npz,json}: fixed inputs, among them *every random number* of the
  sampled pi and of the plan call as arrays (`pi_eps`; `noise_*`: the planner.PlanNoise fields
  per environment), so a port in another framework reproduces them without JAX's PRNG; and
  the outputs of encode, next, reward (logits and decoded), Q (all heads, logits and
  decoded), pi (deterministic and sampled) and plan (action, mean, std, value), with a JSON
  sidecar of provenance and tolerances.
The Q and reward output layers are re-drawn (they are zero at init, which would make the
goldens trivial). Usage: python reference/golden_tdmpc2.py --regen
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pia import golden
from pia.tdmpc2 import config, planner
from pia.tdmpc2 import world_model as wm

OUT = Path(__file__).resolve().parents[1] / "golden" / "tdmpc2"
SEED, OBS_DIM, ACT_DIM, BATCH = 0, 6, 2, 4
NOISE_FIELDS = planner.PlanNoise._fields
TOLERANCES = {
    "z": {"atol": 1e-6, "unit": "simplex weight", "reason": "float32 matmul + softmax"},
    "z_next": {"atol": 1e-6, "unit": "simplex weight", "reason": "float32 matmul + softmax"},
    "reward_logits": {"atol": 1e-5, "unit": "logit", "reason": "float32 3-layer MLP"},
    "reward": {"atol": 1e-5, "unit": "reward", "reason": "decoded logits, symexp near 0"},
    "q_logits": {"atol": 1e-5, "unit": "logit", "reason": "float32 3-layer MLP"},
    "q": {"atol": 1e-5, "unit": "value", "reason": "decoded logits"},
    "pi_mean_action": {"atol": 1e-6, "unit": "action in [-1, 1]", "reason": "float32 MLP"},
    "pi_action": {"atol": 1e-6, "unit": "action in [-1, 1]", "reason": "stored noise"},
    "pi_log_prob": {"atol": 1e-4, "unit": "nat", "reason": "sum over A of logs"},
    "plan_action": {
        "atol": 1e-5,
        "unit": "action in [-1, 1]",
        "reason": "deterministic for a fixed key; top-k and Gumbel argmax may flip under "
        "last-bit changes (XLA version), so a failure here alone points to reassociation",
    },
    "plan_mean": {"atol": 1e-5, "unit": "action in [-1, 1]", "reason": "as plan_action"},
    "plan_std": {"atol": 1e-5, "unit": "action in [-1, 1]", "reason": "as plan_action"},
    "plan_value": {"atol": 1e-4, "unit": "return", "reason": "sum over horizon, as plan_action"},
}


def golden_config() -> config.TDMPC2Config:
    return config.preset("tiny", num_tracks=3)


def golden_params(cfg: config.TDMPC2Config) -> dict:
    """Initial parameters with non-zero reward and Q output layers (seeded)."""
    params = wm.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)
    k_r, k_q = jax.random.split(jax.random.PRNGKey(SEED + 1))
    params["reward"][-1]["w"] = 0.5 * jax.random.normal(k_r, params["reward"][-1]["w"].shape)
    params["q"][-1]["w"] = 0.5 * jax.random.normal(k_q, params["q"][-1]["w"].shape)
    return params


def golden_inputs() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(SEED)
    return {
        "obs": rng.normal(size=(BATCH, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, size=(BATCH, ACT_DIM)).astype(np.float32),
        "track_id": np.array([0, 1, 2, 1], np.int32),
        "source_id": np.array([0, 1, 0, 1], np.int32),
        "prev_mean": rng.uniform(-1, 1, size=(BATCH, 3, ACT_DIM)).astype(np.float32),
        "is_first": np.array([True, False, True, False]),
        # the noise as arrays, not PRNG keys, so a port reproduces pi and plan without JAX
        "pi_eps": np.asarray(jax.random.normal(jax.random.PRNGKey(SEED + 2), (BATCH, ACT_DIM))),
        **{f"noise_{k}": np.asarray(v) for k, v in zip(NOISE_FIELDS, _plan_noise(), strict=True)},
    }


def _plan_noise() -> planner.PlanNoise:
    """One PlanNoise per environment (leading axis BATCH), as `planner.plan` draws it."""
    keys = jax.random.split(jax.random.PRNGKey(SEED + 3), BATCH)
    return jax.vmap(lambda k: planner.draw_noise(k, golden_config(), ACT_DIM))(keys)


def compute_outputs(params: dict, cfg: config.TDMPC2Config, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from parameters and inputs (also used by the test)."""
    task = wm.task_vector(cfg, jnp.asarray(x["track_id"]), jnp.asarray(x["source_id"]))
    z = wm.encode(params, cfg, x["obs"], task)
    z_next = wm.next(params, cfg, z, x["action"], task)
    r_logits = wm.reward(params, cfg, z, x["action"], task)
    q_logits = wm.Q(params["q"], cfg, z, x["action"], task)
    a_mean, _ = wm.pi(params, cfg, z, task, None)
    a, info = wm.pi_with_noise(params, cfg, z, task, jnp.asarray(x["pi_eps"]))
    noise = planner.PlanNoise(*(jnp.asarray(x[f"noise_{k}"]) for k in NOISE_FIELDS))
    out = planner.plan_with_noise(
        params, cfg, x["obs"], task, x["prev_mean"], x["is_first"], jnp.float32(1.0), noise
    )
    values = {
        "z": z,
        "z_next": z_next,
        "reward_logits": r_logits,
        "reward": wm.Q_values(r_logits, cfg),
        "q_logits": q_logits,
        "q": wm.Q_values(q_logits, cfg),
        "pi_mean_action": a_mean,
        "pi_action": a,
        "pi_log_prob": info.log_prob,
        "plan_action": out.action,
        "plan_mean": out.mean,
        "plan_std": out.std,
        "plan_value": out.value,
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build() -> golden.AgentGolden:
    """The seeded params, inputs and outputs that `--regen` writes."""
    cfg = golden_config()
    params = golden_params(cfg)
    inputs = golden_inputs()
    return golden.AgentGolden(
        state=params,
        config=cfg,
        inputs=inputs,
        outputs=compute_outputs(params, cfg, inputs),
        tolerances=TOLERANCES,
        seed=SEED,
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
    )


if __name__ == "__main__":
    golden.regen_main(OUT, "reference/golden_tdmpc2.py", __doc__, build)
