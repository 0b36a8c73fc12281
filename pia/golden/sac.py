"""Golden set `sac`: SAC network outputs, a sampled action and one full update.

With a small config (two hidden layers of 16 for the policy and each Q, batch 8) and seed 0:
- golden/sac/params.npz: the initial SACState (Xavier-uniform weights, zero biases, the target
  Qs as copies, log alpha 0, Adam states), so a port loads the very same weights;
- golden/sac/outputs.npz: fixed inputs, among them *every random number* as arrays (`eps`,
  the N(0, 1) draw of a sampled action; `update_noise_*`, the agent.UpdateNoise fields the
  update draws from its state key), so a port reproduces them without JAX's PRNG; and the
  outputs of the policy (mean, clamped log-std), both Qs, the action and its log-probability
  for the stored noise, the deterministic action, and one `agent.update_with_noise` on a
  stored batch (losses, statistics, the updated policy, Qs, target Qs and log alpha).
"""

from __future__ import annotations

import numpy as np

from pia.golden.agents import agent_files, flat, tol, transition_inputs
from pia.golden.compare import tolerance
from pia.sac.config import SACConfig as CONFIG

SEED, OBS_DIM, ACT_DIM, BATCH = 0, 5, 3, 8
_MLP = "float32 ReLU MLP, reassociation only"
_ADAM = (
    "one Adam step from zero moments: each weight moves by lr g / (|g| + 1e-8) (lr = 3e-4), "
    "insensitive to the size of its gradient unless |g| is near 1e-8; measured: 1e-7 "
    "relative noise on the inputs moves the weights <= 1.5e-8"
)
TOLERANCES = {
    "actor_mean": tol(1e-6, "pre-tanh action", _MLP),
    "actor_log_std": tol(1e-6, "log action", _MLP + "; clamped to [log_std_min, log_std_max]"),
    "q": tol(1e-5, "value", _MLP + ", both Qs"),
    "action": tol(1e-6, "action in (-1, 1)", "tanh(mu + sigma eps), stored eps"),
    "action_log_prob": tol(1e-4, "nat", "sum over A of the squashed Gaussian's log terms"),
    "action_deterministic": tol(1e-6, "action in (-1, 1)", "tanh(mu)"),
    "update_losses": tolerance(
        1e-5,
        5e-5,
        "loss (value^2 for q, nat for the others)",
        "float32 batch means; measured: 1e-7 relative noise on the inputs moves the q loss "
        "(6.7) by <= 2.6e-5",
    ),
    "update_stats": tolerance(
        1e-5,
        1e-5,
        "as named in case.note",
        "float32 batch means; measured: 1e-7 relative noise on the inputs moves them <= 4e-6",
    ),
    "update_policy_params": tol(1e-6, "weight", _ADAM),
    "update_q_params": tol(1e-6, "weight", _ADAM),
    "update_target_q_params": tol(1e-6, "weight", "Polyak step tau; " + _ADAM),
    "update_log_alpha": tol(1e-6, "log temperature", _ADAM),
}
LOSS_KEYS = ("losses/q", "losses/policy", "losses/alpha")
STAT_KEYS = ("train/alpha", "train/entropy", "train/q_mean", "train/target_mean")
"""The order of update_losses and update_stats (agent.update's metrics)."""


def golden_config() -> CONFIG:
    from pia.sac import config

    return config.TINY.replace(batch_size=BATCH, policy_hidden=(16, 16), q_hidden=(16, 16))


def golden_state(cfg: CONFIG):
    import jax

    from pia.sac import agent

    return agent.init(jax.random.PRNGKey(SEED), cfg, OBS_DIM, ACT_DIM)


def golden_inputs(cfg: CONFIG) -> dict[str, np.ndarray]:
    from pia.sac import agent

    noise = agent.draw_update_noise(golden_state(cfg).key, BATCH, ACT_DIM)
    return {
        **transition_inputs(SEED, BATCH, OBS_DIM, ACT_DIM, cfg.gamma**cfg.n_step),
        **{
            f"update_noise_{k}": np.asarray(v)
            for k, v in zip(agent.UpdateNoise._fields, noise, strict=True)
        },
    }


def compute_outputs(state, cfg: CONFIG, x: dict) -> dict[str, np.ndarray]:
    """Everything the goldens record, from a state and inputs (also used by the test)."""
    import jax
    import jax.numpy as jnp

    from pia.sac import agent, networks, squashed_gaussian

    mean, log_std = networks.policy_apply(
        state.policy_params, x["obs"], cfg.log_std_min, cfg.log_std_max
    )
    _, log_prob = squashed_gaussian.sample_with_noise(x["eps"], mean, log_std, cfg.log_prob_eps)
    batch = {
        "obs": x["obs"],
        "action": x["action"],
        "reward": x["batch_reward"],
        "next_obs": x["batch_next_obs"],
        "discount": x["batch_discount"],
    }
    noise = agent.UpdateNoise(*(x[f"update_noise_{k}"] for k in agent.UpdateNoise._fields))
    new, m = agent.update_with_noise(jax.tree_util.tree_map(jnp.copy, state), cfg, batch, noise)
    values = {
        "actor_mean": mean,
        "actor_log_std": log_std,
        "q": networks.q_apply(state.q_params, x["obs"], x["action"]),
        "action": agent.act_with_noise(state.policy_params, x["obs"], x["eps"], cfg),
        "action_log_prob": log_prob,
        "action_deterministic": agent.act(state.policy_params, x["obs"], state.key, cfg, True),
        "update_losses": jnp.stack([m[k] for k in LOSS_KEYS]),
        "update_stats": jnp.stack([m[k] for k in STAT_KEYS]),
        "update_policy_params": flat(new.policy_params),
        "update_q_params": flat(new.q_params),
        "update_target_q_params": flat(new.target_q_params),
        "update_log_alpha": new.log_alpha,
    }
    return {k: np.asarray(v) for k, v in values.items()}


def build():
    return agent_files(
        "sac",
        what="SAC (policy and Qs 16x16, batch 8) policy mean and log-std, both Qs, the "
        "action and its log-probability for stored N(0, 1) noise, the deterministic "
        "action, and one update on a stored batch with its noise stored "
        "(update_noise_*: the agent.UpdateNoise fields).",
        note="batch: obs and action are in/obs, in/action, reward, next_obs, discount "
        "are in/batch_*; update_losses in the order " + ", ".join(LOSS_KEYS) + "; "
        "update_stats in the order " + ", ".join(STAT_KEYS) + "; update_*_params are "
        "the updated parameters flattened in pytree-leaf order (the key order of "
        "params.npz: policy_params/..., q_params/..., target_q_params/...)",
    )
