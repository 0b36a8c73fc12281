"""The TOLD world model of TD-MPC v1 as FOWM uses it: encode, next, reward, pi, Q, V.

Architectures follow [F] `helper.py` (reference/fowm.md, "Architecture"):
- encoder h: [obs, e] -> Linear(enc) -> ELU -> Linear(L) -> LayerNorm -> sigmoid;
- mlp(in, out): Linear(mlp) -> LN -> Mish -> Linear(mlp) -> LN -> Mish -> Linear(out);
- dynamics d: mlp([z, e, a], L) -> LN -> sigmoid;  reward R: mlp([z, e, a], 1);
- policy pi: tanh(mlp([z, e], A)), deterministic;
- Q_k (K stacked), V: Linear(mlp) -> LN -> tanh -> Linear(mlp) -> ELU -> Linear(1) on
  [z, e, a] and [z, e].
Kernels orthogonal (gain 1), biases 0; the last layers of R and each Q are zero ([F] TOLD).
e is the optional one-hot task vector (width cfg.task_dim, 0 by default). Leading axes (...)
are free; L latent, A action, T task, K Qs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pia.fowm.config import FOWMConfig
from pia.tdmpc2.math import mish  # x tanh(softplus(x)), one exponential

Layer = dict[str, jax.Array]
Net = list[Layer]

LN_EPS = 1e-5
"""torch.nn.LayerNorm default."""


def _linear(key: jax.Array, n_in: int, n_out: int, norm: bool = False, zero: bool = False):
    """Orthogonal kernel (n_in, n_out), zero bias; LayerNorm affine params when `norm`."""
    w = jax.nn.initializers.orthogonal(1.0)(key, (n_in, n_out), jnp.float32)
    layer = {"w": jnp.zeros_like(w) if zero else w, "b": jnp.zeros((n_out,), jnp.float32)}
    if norm:
        layer["ln_scale"] = jnp.ones((n_out,), jnp.float32)
        layer["ln_bias"] = jnp.zeros((n_out,), jnp.float32)
    return layer


def _dense(layer: Layer, x: jax.Array) -> jax.Array:
    """x @ w + b, then LayerNorm if the layer has one (structure decides, not flags)."""
    x = x @ layer["w"] + layer["b"]
    if "ln_scale" not in layer:
        return x
    mean = jnp.mean(x, axis=-1, keepdims=True)
    var = jnp.mean((x - mean) ** 2, axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + LN_EPS) * layer["ln_scale"] + layer["ln_bias"]


def _init_mlp(key, n_in: int, hidden: int, n_out: int, out_norm=False, zero_out=False) -> Net:
    k1, k2, k3 = jax.random.split(key, 3)
    return [
        _linear(k1, n_in, hidden, norm=True),
        _linear(k2, hidden, hidden, norm=True),
        _linear(k3, hidden, n_out, norm=out_norm, zero=zero_out),
    ]


def _mlp(net: Net, x: jax.Array) -> jax.Array:
    """[F] `mlp`: two LN + Mish hidden layers; the last layer's LN (dynamics) if present."""
    return _dense(net[2], mish(_dense(net[1], mish(_dense(net[0], x)))))


def _init_value_net(key, n_in: int, hidden: int, zero_out: bool) -> Net:
    k1, k2, k3 = jax.random.split(key, 3)
    return [
        _linear(k1, n_in, hidden, norm=True),
        _linear(k2, hidden, hidden),
        _linear(k3, hidden, 1, zero=zero_out),
    ]


def _value_net(net: Net, x: jax.Array) -> jax.Array:
    """[F] `q`/`v`: LN + tanh, then ELU: (..., in) -> (...)."""
    h = jax.nn.elu(_dense(net[1], jnp.tanh(_dense(net[0], x))))
    return _dense(net[2], h)[..., 0]


def init(key: jax.Array, cfg: FOWMConfig, obs_dim: int, act_dim: int) -> dict:
    """Parameters {encoder, dynamics, reward, pi, q (K stacked), v}."""
    k_enc1, k_enc2, k_dyn, k_rew, k_pi, k_q, k_v = jax.random.split(key, 7)
    L, T, M = cfg.latent_dim, cfg.task_dim, cfg.mlp_dim
    za = L + T + act_dim
    return {
        "encoder": [
            _linear(k_enc1, obs_dim + T, cfg.enc_dim),
            _linear(k_enc2, cfg.enc_dim, L, norm=True),
        ],
        "dynamics": _init_mlp(k_dyn, za, M, L, out_norm=True),
        "reward": _init_mlp(k_rew, za, M, 1, zero_out=True),
        "pi": _init_mlp(k_pi, L + T, M, act_dim),
        "q": jax.vmap(lambda k: _init_value_net(k, za, M, zero_out=True))(
            jax.random.split(k_q, cfg.num_q)
        ),
        "v": _init_value_net(k_v, L + T, M, zero_out=False),
    }


def task_vector(cfg: FOWMConfig, track_id: jax.Array, source_id: jax.Array) -> jax.Array:
    """(B, T): one_hot(track_id) ++ one_hot(source_id), or (B, 0) without conditioning."""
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
    """Concatenate on the last axis, broadcasting leading axes (task (B, T) vs z (H, B, L))."""
    lead = jnp.broadcast_shapes(*(x.shape[:-1] for x in xs))
    return jnp.concatenate([jnp.broadcast_to(x, (*lead, x.shape[-1])) for x in xs], axis=-1)


def encode(params: dict, obs: jax.Array, task: jax.Array) -> jax.Array:
    """h: (..., D) -> (..., L) in (0, 1)."""
    enc = params["encoder"]
    return jax.nn.sigmoid(_dense(enc[1], jax.nn.elu(_dense(enc[0], _cat(obs, task)))))


def next(params: dict, z: jax.Array, a: jax.Array, task: jax.Array) -> jax.Array:
    """d: (..., L), (..., A) -> (..., L) in (0, 1)."""
    return jax.nn.sigmoid(_mlp(params["dynamics"], _cat(z, task, a)))


def reward(params: dict, z: jax.Array, a: jax.Array, task: jax.Array) -> jax.Array:
    """R: (...,) predicted one-step reward."""
    return _mlp(params["reward"], _cat(z, task, a))[..., 0]


def pi(params: dict, z: jax.Array, task: jax.Array) -> jax.Array:
    """Deterministic policy tanh(mlp(z)): (..., A) in (-1, 1)."""
    return jnp.tanh(_mlp(params["pi"], _cat(z, task)))


def pi_sample(mean: jax.Array, eps: jax.Array, std: float, clip: float) -> jax.Array:
    """[F] TruncatedNormal(mean, std).sample(clip): mean + clip(std * eps, +-clip), clamped to
    [-1 + 1e-6, 1 - 1e-6]; eps ~ N(0, I) of mean's shape."""
    x = mean + jnp.clip(std * eps, -clip, clip)
    return jnp.clip(x, -1.0 + 1e-6, 1.0 - 1e-6)


def Q(q_params: Net, z: jax.Array, a: jax.Array, task: jax.Array) -> jax.Array:
    """All K Q-functions: (K, ...)."""
    x = _cat(z, task, a)
    return jax.vmap(lambda p: _value_net(p, x))(q_params)


def V(params: dict, z: jax.Array, task: jax.Array) -> jax.Array:
    """State value V(z): (...,)."""
    return _value_net(params["v"], _cat(z, task))


def pick_two(key: jax.Array, num_q: int) -> jax.Array:
    """(2,) distinct random Q indices ([F] np.random.choice(K, 2, replace=False))."""
    first = jax.random.randint(key, (), 0, num_q)
    offset = jax.random.randint(jax.random.fold_in(key, 1), (), 1, num_q)
    return jnp.stack([first, (first + offset) % num_q]).astype(jnp.int32)


def Q_min2(q_params: Net, idx: jax.Array, z: jax.Array, a: jax.Array, task: jax.Array):
    """min(Q_i, Q_j)(z, a) for the index pair idx (2,); only those two heads run: (...,)."""
    pair = jax.tree_util.tree_map(lambda x: x[idx], q_params)
    return jnp.min(Q(pair, z, a, task), axis=0)


def num_params(tree) -> int:
    return sum(int(x.size) for x in jax.tree_util.tree_leaves(tree))
