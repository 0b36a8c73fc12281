"""Seeded generator of golden/fowm/: TOLD outputs, one full plan with stored noise, one update.

Writes, with the `tiny` preset conditioned on a task (2 tracks, 2 sources) and seed 0:
- golden/fowm/params.{npz,json}: the FOWMState (pia.checkpoint format) with the reward and Q
  output layers re-drawn (they are zero at init, which would make the goldens trivial);
- golden/fowm/outputs.{npz,json}: fixed inputs, among them *every random number* of the plan
  call as arrays (PlanNoise: policy-trajectory noise, Gaussian samples, terminal policy noise,
  Q pairs, the elite-pick uniform, the exploration noise), so a port in another framework
  reproduces the plan without JAX's PRNG; the outputs of encode, next, reward, Q (all heads),
  V, pi (deterministic and with stored noise), plan (action, mean, std, value), and one
  `update` on a stored batch (metrics, updated params; the two Q pairs it draws from the
  state key are recorded too). JSON sidecar: provenance and tolerances.
Usage: python reference/golden_fowm.py --regen
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from pia import golden
from pia.fowm import agent, config, model, planner

OUT = Path(__file__).resolve().parents[1] / "golden" / "fowm"
SEED, OBS_DIM, ACT_DIM, E = 0, 6, 2, 4
NOISE_FIELDS = planner.PlanNoise._fields
_PLAN = (
    "deterministic given the stored noise; top-k and the inverse-CDF pick may flip under "
    "last-bit changes (another XLA), so a failure of plan_* alone points to reassociation"
)
TOLERANCES = {
    "z": {"atol": 1e-6, "unit": "latent in (0, 1)", "reason": "float32 MLP + LN + sigmoid"},
    "z_next": {"atol": 1e-6, "unit": "latent in (0, 1)", "reason": "float32 MLP + sigmoid"},
    "reward": {"atol": 1e-5, "unit": "reward", "reason": "float32 3-layer MLP"},
    "q": {"atol": 1e-5, "unit": "value", "reason": "float32 3-layer MLP, all heads"},
    "v": {"atol": 1e-5, "unit": "value", "reason": "float32 3-layer MLP"},
    "pi": {"atol": 1e-6, "unit": "action in (-1, 1)", "reason": "float32 MLP + tanh"},
    "pi_sample": {"atol": 1e-6, "unit": "action in [-1, 1]", "reason": "stored noise"},
    "plan_action": {"atol": 1e-5, "unit": "action in [-1, 1]", "reason": _PLAN},
    "plan_mean": {"atol": 1e-5, "unit": "action in [-1, 1]", "reason": _PLAN},
    "plan_std": {"atol": 1e-5, "unit": "action in [-1, 1]", "reason": _PLAN},
    "plan_value": {"atol": 1e-4, "unit": "return", "reason": "sum over the horizon; " + _PLAN},
    "update_pairs": {"atol": 0.0, "unit": "Q index", "reason": "drawn from the state key"},
    "update_losses": {"atol": 1e-5, "unit": "loss", "reason": "cons, rew, q, v, wm, pi"},
    "update_params": {"atol": 1e-6, "unit": "weight", "reason": "one clipped Adam step"},
    "update_target": {"atol": 1e-6, "unit": "weight", "reason": "Polyak at step 0"},
}
LOSS_KEYS = ("consistency_loss", "reward_loss", "q_loss", "v_loss", "wm_loss", "pi_loss")


def golden_config() -> config.FOWMConfig:
    return config.preset("tiny", task_conditioning="all", num_tracks=2)


def golden_state(cfg: config.FOWMConfig) -> agent.FOWMState:
    """Initial state with non-zero reward and Q output layers (seeded)."""
    s = agent.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)
    k_r, k_q = jax.random.split(jax.random.PRNGKey(SEED + 1))
    p = s.params
    p["reward"][-1]["w"] = 0.5 * jax.random.normal(k_r, p["reward"][-1]["w"].shape)
    p["q"][-1]["w"] = 0.5 * jax.random.normal(k_q, p["q"][-1]["w"].shape)
    return s._replace(params=p, target={"encoder": p["encoder"], "q": p["q"]})


def golden_inputs(cfg: config.FOWMConfig) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(SEED)
    H, B = cfg.horizon, cfg.batch_size
    noise = planner.draw_noise_batch(jax.random.PRNGKey(SEED + 2), cfg, E, ACT_DIM)
    term = np.zeros((B, H), np.float32)
    term[::3, -1] = 1.0
    return {
        "obs": rng.normal(size=(E, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (E, ACT_DIM)).astype(np.float32),
        "track_id": np.array([0, 1, 1, 0], np.int32),
        "source_id": np.array([0, 0, 1, 1], np.int32),
        "prev_mean": rng.uniform(-1, 1, (E, H, ACT_DIM)).astype(np.float32),
        "is_first": np.array([True, False, True, False]),
        "pi_eps": rng.normal(size=(E, ACT_DIM)).astype(np.float32),
        **{f"noise_{k}": np.asarray(v) for k, v in zip(NOISE_FIELDS, noise, strict=True)},
        "batch_obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "batch_action": rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32),
        "batch_reward": rng.normal(size=(B, H)).astype(np.float32),
        "batch_terminated": term,
        "batch_track_id": (np.arange(B) % 2).astype(np.int32),
        "batch_source_id": (np.arange(B) // 4 % 2).astype(np.int32),
    }


def compute_outputs(state: agent.FOWMState, cfg, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from a state and inputs (also used by the test)."""
    p = state.params
    task = model.task_vector(cfg, jnp.asarray(x["track_id"]), jnp.asarray(x["source_id"]))
    z = model.encode(p, x["obs"], task)
    a_pi = model.pi(p, z, task)
    noise = planner.PlanNoise(*(jnp.asarray(x[f"noise_{k}"]) for k in NOISE_FIELDS))
    out = planner.plan(
        p, cfg, x["obs"], task, x["prev_mean"], x["is_first"], jnp.float32(1.0), noise
    )
    _, k_v, k_pi = jax.random.split(state.key, 3)
    pairs = jnp.stack([model.pick_two(k_v, cfg.num_q), model.pick_two(k_pi, cfg.num_q)])
    batch = {k[6:]: v for k, v in x.items() if k.startswith("batch_")}
    new, m = agent.update(jax.tree_util.tree_map(jnp.copy, state), cfg, batch)
    values = {
        "z": z,
        "z_next": model.next(p, z, x["action"], task),
        "reward": model.reward(p, z, x["action"], task),
        "q": model.Q(p["q"], z, x["action"], task),
        "v": model.V(p, z, task),
        "pi": a_pi,
        "pi_sample": model.pi_sample(a_pi, x["pi_eps"], cfg.min_std, cfg.policy_noise_clip),
        "plan_action": out.action,
        "plan_mean": out.mean,
        "plan_std": out.std,
        "plan_value": out.value,
        "update_pairs": pairs,
        "update_losses": jnp.stack([m[f"fowm/{k}"] for k in LOSS_KEYS]),
        "update_params": golden.flat(new.params),
        "update_target": golden.flat(new.target),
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
        note="update_losses in the order " + ", ".join(LOSS_KEYS) + "; update_params and "
        "update_target are flattened in pytree-leaf order; noise_* are the PlanNoise fields",
    )


if __name__ == "__main__":
    golden.regen_main(OUT, "reference/golden_fowm.py", __doc__, build)
