"""Golden set `tdmpc2`: the world model's outputs and one full MPPI plan.

With the `tiny` preset (3 tracks) and seed 0:
- golden/tdmpc2/params.npz: the initial world-model parameters with the reward and Q output
  layers re-drawn (they are zero at init, which would make the goldens trivial);
- golden/tdmpc2/outputs.npz: fixed inputs, among them *every random number* of the sampled
  pi and of the plan call as arrays (`pi_eps`; `noise_*`: the planner.PlanNoise fields per
  environment), so a port in another framework reproduces them without JAX's PRNG; and the
  outputs of encode, next, reward (logits and decoded), Q (all heads, logits and decoded),
  pi (deterministic and sampled) and plan (action, mean, std, value).
"""

from __future__ import annotations

import numpy as np

from pia.golden.agents import AgentGolden, files, tol
from pia.tdmpc2.config import TDMPC2Config as CONFIG

SEED, OBS_DIM, ACT_DIM, BATCH = 0, 6, 2, 4
_PLAN = (
    "deterministic for the stored noise; top-k and Gumbel argmax may flip under last-bit "
    "changes (XLA version), so a failure here alone points to reassociation"
)
TOLERANCES = {
    "z": tol(1e-6, "simplex weight", "float32 matmul + softmax"),
    "z_next": tol(1e-6, "simplex weight", "float32 matmul + softmax"),
    "reward_logits": tol(1e-5, "logit", "float32 3-layer MLP"),
    "reward": tol(1e-5, "reward", "decoded logits, symexp near 0"),
    "q_logits": tol(1e-5, "logit", "float32 3-layer MLP"),
    "q": tol(1e-5, "value", "decoded logits"),
    "pi_mean_action": tol(1e-6, "action in [-1, 1]", "float32 MLP"),
    "pi_action": tol(1e-6, "action in [-1, 1]", "stored noise"),
    "pi_log_prob": tol(1e-4, "nat", "sum over A of logs"),
    "plan_action": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_mean": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_std": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_value": tol(1e-4, "return", "sum over the horizon; " + _PLAN),
}


def golden_config() -> CONFIG:
    from pia.tdmpc2 import config

    return config.preset("tiny", num_tracks=3)


def golden_state(cfg: CONFIG) -> dict:
    """Initial world-model parameters with non-zero reward and Q output layers (seeded)."""
    import jax

    from pia.tdmpc2 import world_model as wm

    params = wm.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)
    k_r, k_q = jax.random.split(jax.random.PRNGKey(SEED + 1))
    params["reward"][-1]["w"] = 0.5 * jax.random.normal(k_r, params["reward"][-1]["w"].shape)
    params["q"][-1]["w"] = 0.5 * jax.random.normal(k_q, params["q"][-1]["w"].shape)
    return params


def _plan_noise(cfg: CONFIG):
    """One PlanNoise per environment (leading axis BATCH), as `planner.plan` draws it."""
    import jax

    from pia.tdmpc2 import planner

    keys = jax.random.split(jax.random.PRNGKey(SEED + 3), BATCH)
    return jax.vmap(lambda k: planner.draw_noise(k, cfg, ACT_DIM))(keys)


def golden_inputs(cfg: CONFIG) -> dict[str, np.ndarray]:
    import jax

    from pia.tdmpc2 import planner

    rng = np.random.default_rng(SEED)
    noise = _plan_noise(cfg)
    return {
        "obs": rng.normal(size=(BATCH, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, size=(BATCH, ACT_DIM)).astype(np.float32),
        "track_id": np.array([0, 1, 2, 1], np.int32),
        "source_id": np.array([0, 1, 0, 1], np.int32),
        "prev_mean": rng.uniform(-1, 1, size=(BATCH, 3, ACT_DIM)).astype(np.float32),
        "is_first": np.array([True, False, True, False]),
        # the noise as arrays, not PRNG keys, so a port reproduces pi and plan without JAX
        "pi_eps": np.asarray(jax.random.normal(jax.random.PRNGKey(SEED + 2), (BATCH, ACT_DIM))),
        **{
            f"noise_{k}": np.asarray(v)
            for k, v in zip(planner.PlanNoise._fields, noise, strict=True)
        },
    }


def compute_outputs(params: dict, cfg: CONFIG, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from parameters and inputs (also used by the test)."""
    import jax.numpy as jnp

    from pia.tdmpc2 import planner
    from pia.tdmpc2 import world_model as wm

    task = wm.task_vector(cfg, jnp.asarray(x["track_id"]), jnp.asarray(x["source_id"]))
    z = wm.encode(params, cfg, x["obs"], task)
    z_next = wm.next(params, cfg, z, x["action"], task)
    r_logits = wm.reward(params, cfg, z, x["action"], task)
    q_logits = wm.Q(params["q"], cfg, z, x["action"], task)
    a_mean, _ = wm.pi(params, cfg, z, task, None)
    a, info = wm.pi_with_noise(params, cfg, z, task, jnp.asarray(x["pi_eps"]))
    noise = planner.PlanNoise(*(jnp.asarray(x[f"noise_{k}"]) for k in planner.PlanNoise._fields))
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


def build():
    cfg = golden_config()
    params = golden_state(cfg)
    inputs = golden_inputs(cfg)
    return files(
        "tdmpc2",
        AgentGolden(
            state=params,
            config=cfg,
            inputs=inputs,
            outputs=compute_outputs(params, cfg, inputs),
            tolerances=TOLERANCES,
            seed=SEED,
            obs_dim=OBS_DIM,
            act_dim=ACT_DIM,
            what="TD-MPC2 (tiny, 3 tracks) world-model outputs (encode, next, reward, Q, pi "
            "with stored noise) and one 4-env MPPI plan with all its noise stored "
            "(noise_*: the planner.PlanNoise fields).",
        ),
    )
