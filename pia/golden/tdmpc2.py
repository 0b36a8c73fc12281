"""Golden set `tdmpc2`: the world model's outputs, one full MPPI plan and one update.

With the `tiny` preset (3 tracks) and seed 0:
- golden/tdmpc2/params.npz: the initial world-model parameters with the reward and Q output
  layers re-drawn (they are zero at init, which would make the goldens trivial);
- golden/tdmpc2/outputs.npz: fixed inputs, among them *every random number* of the sampled
  pi, of the plan call and of the update as arrays (`pi_eps`; `noise_*`: the
  planner.PlanNoise fields per environment; `update_noise_*`: the agent.UpdateNoise fields),
  so a port in another framework reproduces them without JAX's PRNG; and the outputs of
  encode, next, reward (logits and decoded), Q (all heads, logits and decoded), pi
  (deterministic and sampled), plan (action, mean, std, value) and one
  `agent.update_with_noise` on a stored batch (losses, statistics, the updated parameters
  and target Qs) from the fresh training state of params.npz (`agent.initial_state`: target
  Qs = the Qs, Adam moments and counts 0, value scale S = 1).
"""

from __future__ import annotations

import numpy as np

from pia.golden.agents import agent_files, flat, tol
from pia.golden.compare import tolerance
from pia.tdmpc2.config import TDMPC2Config as CONFIG

SEED, OBS_DIM, ACT_DIM, BATCH = 0, 6, 2, 4
UPDATE_KEY_SEED = SEED + 4
"""The update's state key is PRNGKey(UPDATE_KEY_SEED) (its noise is stored; a port ignores it)."""
BATCH_SEED = (SEED, 7)
"""numpy default_rng seed of the update batch (its own generator: the older inputs stay)."""
_PLAN = (
    "deterministic for the stored noise; 6 iterations of elite selection and softmax "
    "weighting amplify last-bit differences: measured 2.1e-5 between two x86 CPUs (Intel "
    "Xeon, the writer, and AMD EPYC, 2026-12-22); top-k and Gumbel argmax may flip under "
    "last-bit changes, so a failure here alone points to reassociation"
)
_CROSS_CPU = "(Intel Xeon, the writer, vs AMD EPYC, 2026-12-22)"
TOLERANCES = {
    "z": tol(1e-6, "simplex weight", "float32 matmul + softmax"),
    "z_next": tol(1e-6, "simplex weight", "float32 matmul + softmax"),
    "reward_logits": tol(1e-5, "logit", "float32 3-layer MLP"),
    "reward": tolerance(
        1e-5,
        3e-5,
        "reward",
        "decoded logits: symexp of the expected bin amplifies the logits' last bits by "
        "~|r|, as for q; measured 5.3e-5 at |r| ~ 31.5 when mish's float32 evaluation changed "
        "from tanh(softplus(x)) to its one-exponential form (2026-12-24)",
    ),
    "q_logits": tol(1e-5, "logit", "float32 3-layer MLP"),
    "q": tolerance(
        1e-5,
        3e-5,
        "value",
        "decoded logits: symexp of the expected bin "
        "amplifies the logits' last bits by ~|q|; measured 6.1e-5 at |q| ~ 10 " + _CROSS_CPU,
    ),
    "pi_mean_action": tol(1e-6, "action in [-1, 1]", "float32 MLP"),
    "pi_action": tol(1e-6, "action in [-1, 1]", "stored noise"),
    "pi_log_prob": tol(1e-4, "nat", "sum over A of logs"),
    "plan_action": tol(1e-4, "action in [-1, 1]", _PLAN),
    "plan_mean": tol(1e-4, "action in [-1, 1]", _PLAN),
    "plan_std": tol(1e-4, "action in [-1, 1]", _PLAN),
    "plan_value": tolerance(
        1e-4,
        3e-4,
        "return",
        "sum over the horizon of decoded rewards "
        "and the terminal Q; measured 7.7e-4 at 13.6 " + _CROSS_CPU + "; " + _PLAN,
    ),
    "update_losses": tolerance(
        1e-5,
        1e-5,
        "loss (nat for the CE terms)",
        "float32 forward of the whole update, batch means; measured: 1e-7 relative noise on "
        "the batch moves them <= 1e-6",
    ),
    "update_stats": tolerance(
        1e-5,
        1e-4,
        "as named in case.note",
        "batch means and the gradients' global norms, float32; measured: 1e-7 relative noise "
        "on the batch moves them <= 1.5e-5 (the grad norms)",
    ),
    "update_params": tol(
        2e-5,
        "weight",
        "one clipped Adam step from zero moments moves each weight by lr g / (|g| + 1e-8) "
        "(lr = 3e-4): insensitive to g unless |g| is near 1e-8, where a last-bit change of g "
        "moves it much more; measured: 1e-7 relative noise on the batch moves the weights "
        "<= 2e-6. A few weights off by less than 2 lr = 6e-4 while the losses pass point to "
        "a near-zero gradient, not a wrong update",
    ),
    "update_target_q": tol(
        1e-6, "weight", "Polyak step tau = 0.01 towards the updated Qs (measured <= 2e-9)"
    ),
}
LOSS_KEYS = ("consistency_loss", "reward_loss", "value_loss", "wm_loss", "pi_loss")
STAT_KEYS = (
    "td_target_mean", "pi_q_mean", "value_scale", "pi_entropy", "wm_grad_norm", "pi_grad_norm",
)  # fmt: skip
"""The order of update_losses and update_stats (agent.update's train/<key> metrics)."""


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


def update_state(params: dict, cfg: CONFIG):
    """The fresh training state the update golden starts from (agent.initial_state)."""
    import jax

    from pia.tdmpc2 import agent

    return agent.initial_state(params, cfg, jax.random.PRNGKey(UPDATE_KEY_SEED))


def _update_inputs(cfg: CONFIG) -> dict[str, np.ndarray]:
    """A batch of sequences (batch-major, as agent.update takes it) and the UpdateNoise the
    update draws from its state key, as arrays."""
    import jax

    from pia.tdmpc2 import agent

    rng = np.random.default_rng(BATCH_SEED)
    H, B = cfg.horizon, cfg.batch_size
    term = np.zeros((B, H), np.float32)
    term[::3, -1] = 1.0  # a crash at the end of every third window ends its bootstrap
    key = jax.random.PRNGKey(UPDATE_KEY_SEED)
    noise = agent.draw_update_noise(key, cfg, B, ACT_DIM)
    return {
        "batch_obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "batch_action": rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32),
        "batch_reward": rng.normal(size=(B, H)).astype(np.float32),
        "batch_terminated": term,
        "batch_track_id": (np.arange(B) % cfg.num_tracks).astype(np.int32),
        "batch_source_id": (np.arange(B) // 2 % cfg.num_sources).astype(np.int32),
        **{
            f"update_noise_{k}": np.asarray(v)
            for k, v in zip(agent.UpdateNoise._fields, noise, strict=True)
        },
    }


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
        **_update_inputs(cfg),
    }


def compute_outputs(params: dict, cfg: CONFIG, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from parameters and inputs (also used by the test)."""
    import jax
    import jax.numpy as jnp

    from pia.tdmpc2 import agent, planner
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
    batch = {k[6:]: v for k, v in x.items() if k.startswith("batch_")}
    update_noise = agent.UpdateNoise(*(x[f"update_noise_{k}"] for k in agent.UpdateNoise._fields))
    state = update_state(jax.tree_util.tree_map(jnp.copy, params), cfg)  # donated
    new, m = agent.update_with_noise(state, cfg, batch, update_noise)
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
        "update_losses": jnp.stack([m[f"train/{k}"] for k in LOSS_KEYS]),
        "update_stats": jnp.stack([m[f"train/{k}"] for k in STAT_KEYS]),
        "update_params": flat(new.params),
        "update_target_q": flat(new.target_q),
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build():
    return agent_files(
        "tdmpc2",
        what="TD-MPC2 (tiny, 3 tracks) world-model outputs (encode, next, reward, Q, pi "
        "with stored noise), one 4-env MPPI plan with all its noise stored (noise_*: the "
        "planner.PlanNoise fields) and one update on a stored batch with all its noise "
        "stored (update_noise_*: the agent.UpdateNoise fields).",
        note="update: from agent.initial_state(params.npz) (target Qs = the Qs, Adam "
        "moments and counts 0, value scale S = 1), batch_* batch-major as agent.update "
        "takes it; update_losses in the order " + ", ".join(LOSS_KEYS) + "; update_stats "
        "in the order " + ", ".join(STAT_KEYS) + "; update_params and update_target_q "
        "flattened in pytree-leaf order (the key order of params.npz, q/ for the target); "
        "noise_* are the PlanNoise fields",
    )
