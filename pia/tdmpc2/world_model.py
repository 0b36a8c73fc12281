"""The TD-MPC2 world model: encode, next, reward, Q, pi, each conditioned on the task.

Task conditioning (Section 3.4): a one-hot track id concatenated with a one-hot source id
(ODE vs target) is appended to the input of every component, where [T] appends its learned
task embedding: [obs, e] -> encoder, [z, e] -> pi, [z, e, a] -> dynamics, reward, Q.
Shapes: leading axes (...) are free; L latent, A action, T task, K Qs, bins num_bins.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from pia.tdmpc2 import nets
from pia.tdmpc2.config import TDMPC2Config
from pia.tdmpc2.math import gaussian_logprob, simnorm, squash_log_std, tanh_log_det, two_hot_inv


def init(key: jax.Array, cfg: TDMPC2Config, obs_dim: int, act_dim: int) -> dict:
    """Parameters {encoder, dynamics, reward, q (stacked K), pi}, plus termination when
    cfg.episodic ([T] WorldModel + init)."""
    k_enc, k_dyn, k_rew, k_q, k_pi = jax.random.split(key, 5)
    L, T, H = cfg.latent_dim, cfg.task_dim, cfg.mlp_dim
    enc_hidden = max(cfg.num_enc_layers - 1, 1) * [cfg.enc_dim]
    params = {
        "encoder": nets.init_mlp(k_enc, obs_dim + T, enc_hidden, L, out_norm=True),
        "dynamics": nets.init_mlp(k_dyn, L + T + act_dim, [H, H], L, out_norm=True),
        "reward": nets.init_mlp(k_rew, L + T + act_dim, [H, H], cfg.num_bins, zero_out=True),
        "q": nets.init_ensemble(
            k_q,
            cfg.num_q,
            lambda k: nets.init_mlp(k, L + T + act_dim, [H, H], cfg.num_bins, zero_out=True),
        ),
        "pi": nets.init_mlp(k_pi, L + T, [H, H], 2 * act_dim),
    }
    if cfg.episodic:  # its own key: the other components are the same with or without it
        k_term = jax.random.fold_in(key, 6)
        params["termination"] = nets.init_mlp(k_term, L + T, [H, H], 1)
    return params


def task_vector(cfg: TDMPC2Config, track_id: jax.Array, source_id: jax.Array) -> jax.Array:
    """(B, T) float32: one_hot(track_id, num_tracks) ++ one_hot(source_id, num_sources).

    Empty (B, 0) under task_conditioning = 'none'. Ids must be in range (checked by the agent).
    """
    if cfg.task_conditioning == "none":
        return jnp.zeros((*jnp.shape(track_id), 0), jnp.float32)
    return jnp.concatenate(
        [
            jax.nn.one_hot(track_id, cfg.num_tracks, dtype=jnp.float32),
            jax.nn.one_hot(source_id, cfg.num_sources, dtype=jnp.float32),
        ],
        axis=-1,
    )


def _cat(*xs: jax.Array) -> jax.Array:
    """Concatenate on the last axis, broadcasting the leading axes (the task vector is (B, T)
    while z may be (H, B, L))."""
    lead = jnp.broadcast_shapes(*(x.shape[:-1] for x in xs))
    return jnp.concatenate([jnp.broadcast_to(x, (*lead, x.shape[-1])) for x in xs], axis=-1)


def encode(params: dict, cfg: TDMPC2Config, obs: jax.Array, task: jax.Array) -> jax.Array:
    """h: (..., D) observations -> (..., L) latents on a product of simplices."""
    return nets.mlp(
        params["encoder"], _cat(obs, task), out_act=lambda x: simnorm(x, cfg.simnorm_dim)
    )


def next(params: dict, cfg: TDMPC2Config, z: jax.Array, a: jax.Array, task: jax.Array):
    """d: latent dynamics (..., L), (..., A) -> (..., L)."""
    return nets.mlp(
        params["dynamics"], _cat(z, task, a), out_act=lambda x: simnorm(x, cfg.simnorm_dim)
    )


def reward(params: dict, cfg: TDMPC2Config, z: jax.Array, a: jax.Array, task: jax.Array):
    """R: (..., num_bins) reward logits (decode with `two_hot_inv`)."""
    return nets.mlp(params["reward"], _cat(z, task, a))


def termination_logit(params: dict, cfg: TDMPC2Config, z: jax.Array, task: jax.Array):
    """(...,) logit of P(episode terminated on arriving at latent z) ([T] termination)."""
    return nets.mlp(params["termination"], _cat(z, task))[..., 0]


def Q(
    q_params: nets.MLP,
    cfg: TDMPC2Config,
    z: jax.Array,
    a: jax.Array,
    task: jax.Array,
    keep: jax.Array | None = None,
) -> jax.Array:
    """All K Q-functions: (K, ..., num_bins) logits. `keep` (K, ..., mlp_dim), the members'
    dropout masks of their first hidden layer, enables dropout (training only)."""
    return nets.ensemble(q_params, _cat(z, task, a), dropout_rate=cfg.dropout, keep=keep)


def Q_values(q_logits: jax.Array, cfg: TDMPC2Config) -> jax.Array:
    """Decode (K, ..., num_bins) logits to (K, ...) scalar values."""
    return two_hot_inv(q_logits, cfg.vmin, cfg.vmax)


def pick_two(key: jax.Array, num_q: int) -> jax.Array:
    """(2,) indices of two distinct random Q-functions ([T] picks one pair per call)."""
    first = jax.random.randint(key, (), 0, num_q)
    offset = jax.random.randint(jax.random.fold_in(key, 1), (), 1, num_q)
    return jnp.stack([first, (first + offset) % num_q])


def select_members(q_params: nets.MLP, idx: jax.Array) -> nets.MLP:
    """The sub-ensemble idx (M,) of stacked Q parameters, so only M heads are evaluated."""
    return jax.tree_util.tree_map(lambda x: x[idx], q_params)


class PolicyInfo(NamedTuple):
    mean: jax.Array  # (..., A) pre-tanh mean
    log_std: jax.Array  # (..., A)
    log_prob: jax.Array  # (...,) log-prob of the squashed action (tanh-corrected)
    scaled_entropy: jax.Array  # (...,) -A * Gaussian log-prob before the tanh correction

    def entropy(self, form: str) -> jax.Array:
        """(...,) the policy loss's entropy term: 'squashed' -log_prob, 'gaussian' scaled."""
        return -self.log_prob if form == "squashed" else self.scaled_entropy


def pi(
    params: dict, cfg: TDMPC2Config, z: jax.Array, task: jax.Array, key: jax.Array | None
) -> tuple[jax.Array, PolicyInfo]:
    """Policy prior: a = tanh(mu + sigma * eps), eps ~ N(0, I) drawn from `key`;
    deterministic tanh(mu) if `key` is None. `pi_with_noise` takes eps itself."""
    if key is None:
        return pi_with_noise(params, cfg, z, task, None)
    lead = jnp.broadcast_shapes(jnp.shape(z)[:-1], jnp.shape(task)[:-1])
    shape = (*lead, params["pi"][-1]["b"].shape[-1] // 2)  # (..., A)
    return pi_with_noise(params, cfg, z, task, jax.random.normal(key, shape))


def pi_with_noise(
    params: dict, cfg: TDMPC2Config, z: jax.Array, task: jax.Array, eps: jax.Array | None
) -> tuple[jax.Array, PolicyInfo]:
    """`pi` with its standard-normal noise eps (..., A) given (None: tanh(mu)), so a port
    reproduces a sampled action without JAX's PRNG.

    `scaled_entropy` follows current [T]: its entropy_scale cancels the tanh correction, leaving
    -A * (Gaussian log-prob) (reference/tdmpc2.md).
    """
    out = nets.mlp(params["pi"], _cat(z, task))
    mean, raw_log_std = jnp.split(out, 2, axis=-1)
    log_std = squash_log_std(raw_log_std, cfg.log_std_min, cfg.log_std_max)
    eps = jnp.zeros_like(mean) if eps is None else eps
    gauss_lp = gaussian_logprob(eps, log_std)
    action = jnp.tanh(mean + jnp.exp(log_std) * eps)
    log_prob = gauss_lp - tanh_log_det(action)
    scaled_entropy = -mean.shape[-1] * gauss_lp
    return action, PolicyInfo(mean, log_std, log_prob, scaled_entropy)
