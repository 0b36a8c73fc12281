"""Golden set `fowm`: TOLD outputs, one full plan with stored noise, one update.

With the `tiny` preset conditioned on a task (2 tracks, 2 sources) and seed 0:
- golden/fowm/params.npz: the FOWMState with the reward and Q output layers re-drawn (they
  are zero at init, which would make the goldens trivial);
- golden/fowm/outputs.npz: fixed inputs, among them *every random number* of the plan call
  as arrays (PlanNoise: policy-trajectory noise, Gaussian samples, terminal policy noise, Q
  pairs, the elite-pick uniform, the exploration noise), so a port in another framework
  reproduces the plan without JAX's PRNG; the outputs of encode, next, reward, Q (all
  heads), V, pi (deterministic and with stored noise), plan (action, mean, std, value), and
  one `update` on a stored batch (metrics, updated params; the two Q pairs it draws from the
  state key are recorded too).
"""

from __future__ import annotations

import numpy as np

from pia.fowm.config import FOWMConfig as CONFIG
from pia.golden.agents import agent_files, flat, tol

SEED, OBS_DIM, ACT_DIM, E = 0, 6, 2, 4
_PLAN = (
    "deterministic given the stored noise; top-k and the inverse-CDF pick may flip under "
    "last-bit changes (another XLA), so a failure of plan_* alone points to reassociation"
)
TOLERANCES = {
    "z": tol(1e-6, "latent in (0, 1)", "float32 MLP + LN + sigmoid"),
    "z_next": tol(1e-6, "latent in (0, 1)", "float32 MLP + sigmoid"),
    "reward": tol(1e-5, "reward", "float32 3-layer MLP"),
    "q": tol(1e-5, "value", "float32 3-layer MLP, all heads"),
    "v": tol(1e-5, "value", "float32 3-layer MLP"),
    "pi": tol(1e-6, "action in (-1, 1)", "float32 MLP + tanh"),
    "pi_sample": tol(1e-6, "action in [-1, 1]", "stored noise"),
    "plan_action": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_mean": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_std": tol(1e-5, "action in [-1, 1]", _PLAN),
    "plan_value": tol(1e-4, "return", "sum over the horizon; " + _PLAN),
    "update_pairs": tol(0.0, "Q index", "drawn from the state key"),
    "update_losses": tol(1e-5, "loss", "cons, rew, q, v, wm, pi"),
    "update_params": tol(1e-6, "weight", "one clipped Adam step"),
    "update_target": tol(1e-6, "weight", "Polyak at step 0"),
}
LOSS_KEYS = ("consistency_loss", "reward_loss", "q_loss", "v_loss", "wm_loss", "pi_loss")


def golden_config() -> CONFIG:
    from pia.fowm import config

    return config.preset("tiny", task_conditioning="all", num_tracks=2)


def golden_state(cfg: CONFIG):
    """Initial state with non-zero reward and Q output layers (seeded)."""
    import jax

    from pia.fowm import agent

    s = agent.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)
    k_r, k_q = jax.random.split(jax.random.PRNGKey(SEED + 1))
    p = s.params
    p["reward"][-1]["w"] = 0.5 * jax.random.normal(k_r, p["reward"][-1]["w"].shape)
    p["q"][-1]["w"] = 0.5 * jax.random.normal(k_q, p["q"][-1]["w"].shape)
    return s._replace(params=p, target={"encoder": p["encoder"], "q": p["q"]})


def golden_inputs(cfg: CONFIG) -> dict[str, np.ndarray]:
    import jax

    from pia.fowm import planner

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
        **{
            f"noise_{k}": np.asarray(v)
            for k, v in zip(planner.PlanNoise._fields, noise, strict=True)
        },
        "batch_obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "batch_action": rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32),
        "batch_reward": rng.normal(size=(B, H)).astype(np.float32),
        "batch_terminated": term,
        "batch_track_id": (np.arange(B) % 2).astype(np.int32),
        "batch_source_id": (np.arange(B) // 4 % 2).astype(np.int32),
    }


def compute_outputs(state, cfg: CONFIG, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from a state and inputs (also used by the test)."""
    import jax
    import jax.numpy as jnp

    from pia.fowm import agent, model, planner

    p = state.params
    task = model.task_vector(cfg, jnp.asarray(x["track_id"]), jnp.asarray(x["source_id"]))
    z = model.encode(p, x["obs"], task)
    a_pi = model.pi(p, z, task)
    noise = planner.PlanNoise(*(jnp.asarray(x[f"noise_{k}"]) for k in planner.PlanNoise._fields))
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
        "update_params": flat(new.params),
        "update_target": flat(new.target),
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build():
    return agent_files(
        "fowm",
        what="FOWM (TD-MPC v1, tiny, task-conditioned) TOLD outputs (encode, next, "
        "reward, all Qs, V, pi, pi with stored noise), one 4-env plan with all its noise "
        "stored, and one update on a stored batch.",
        note="update_losses in the order " + ", ".join(LOSS_KEYS) + "; update_params and "
        "update_target are flattened in pytree-leaf order; noise_* are the PlanNoise fields",
    )
