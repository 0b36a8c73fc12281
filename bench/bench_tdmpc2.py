"""Plan latency and update time of pia.tdmpc2, per preset, against a minimal plain-JAX MPPI.

The lower bound is a bare MPPI of the same shapes (encoder, dynamics, reward, policy and two Q
MLPs of the preset's widths, same N, H, iterations, elites) with none of the implementation's
structure (no task vector, no ensemble vmap, no warm-start plumbing). Calls alternate between
all variants so all see the same machine load. Prints medians (ms) and the overhead ratio;
for the plan without penalty and each update also its matrix products' FLOPs and their rate,
against two dense layers of the preset's MLP width (over N samples, or batch x (H + 1) rows)
in the same run (bench/flops.py): near 1, the call is bound by its arithmetic.
Usage: python bench/bench_tdmpc2.py [--presets tiny small paper] [--repeats 20]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from flops import matmul_flops, matmul_rate  # noqa: E402

from pia.env.actions import ACT_DIM  # noqa: E402  (the racing env: [steer, throttle, brake])
from pia.env.observation import OBS_DIM  # noqa: E402  (its 125 ACGym channels)
from pia.tdmpc2 import agent, config  # noqa: E402
from pia.tdmpc2 import world_model as wm  # noqa: E402
from pia.tdmpc2.math import mish  # noqa: E402
from pia.tdmpc2.planner import plan  # noqa: E402


def _mlp_init(key, dims):
    keys = jax.random.split(key, len(dims) - 1)
    return [
        (0.02 * jax.random.normal(k, (i, o)), jnp.zeros(o))
        for k, i, o in zip(keys, dims[:-1], dims[1:], strict=True)
    ]


def _mlp(layers, x):
    for w, b in layers[:-1]:
        x = x @ w + b
        x = (x - x.mean(-1, keepdims=True)) * jax.lax.rsqrt(x.var(-1, keepdims=True) + 1e-5)
        x = mish(x)  # the activation is math, not structure: the same function as pia's
    w, b = layers[-1]
    return x @ w + b


def minimal_mppi_factory(cfg: config.TDMPC2Config):
    """A bare MPPI over MLPs of the preset's shapes: the lower bound of the comparison."""
    L, M, A, bins = cfg.latent_dim, cfg.mlp_dim, ACT_DIM, cfg.num_bins
    ks = jax.random.split(jax.random.PRNGKey(0), 6)
    net = {
        "enc": _mlp_init(ks[0], [OBS_DIM, cfg.enc_dim, L]),
        "dyn": _mlp_init(ks[1], [L + A, M, M, L]),
        "rew": _mlp_init(ks[2], [L + A, M, M, bins]),
        "pi": _mlp_init(ks[3], [L, M, M, 2 * A]),
        "q1": _mlp_init(ks[4], [L + A, M, M, bins]),
        "q2": _mlp_init(ks[5], [L + A, M, M, bins]),
    }
    centres = jnp.linspace(cfg.vmin, cfg.vmax, bins)

    def dec(logits):
        return jnp.sum(jax.nn.softmax(logits) * centres, -1)

    def norm(x):
        return jax.nn.softmax(x.reshape(*x.shape[:-1], -1, 8), -1).reshape(x.shape)

    @jax.jit
    def mppi(net, obs, key):
        z0 = norm(_mlp(net["enc"], obs))
        n_s = cfg.num_samples - cfg.num_pi_trajs
        k1, k2 = jax.random.split(key)
        pi_a = jnp.tanh(
            _mlp(net["pi"], jnp.broadcast_to(z0, (cfg.horizon, cfg.num_pi_trajs, L)))[..., :A]
            + jax.random.normal(k1, (cfg.horizon, cfg.num_pi_trajs, A))
        )

        def value(a):  # (H, N, A) -> (N,)
            def step(c, a_t):
                z, g, d = c
                za = jnp.concatenate([z, a_t], -1)
                return (
                    norm(_mlp(net["dyn"], za)),
                    g + d * dec(_mlp(net["rew"], za)),
                    d * cfg.discount,
                ), None

            (z, g, d), _ = jax.lax.scan(
                step, (jnp.broadcast_to(z0, (a.shape[1], L)), jnp.zeros(a.shape[1]), 1.0), a
            )
            za = jnp.concatenate([z, jnp.tanh(_mlp(net["pi"], z)[..., :A])], -1)
            return g + d * 0.5 * (dec(_mlp(net["q1"], za)) + dec(_mlp(net["q2"], za)))

        def it(c, eps):
            mu, sd = c
            a = jnp.concatenate([pi_a, jnp.clip(mu[:, None] + sd[:, None] * eps, -1, 1)], 1)
            v, idx = jax.lax.top_k(value(a), cfg.num_elites)
            w = jax.nn.softmax(cfg.temperature * v)
            e = a[:, idx]
            mu = jnp.einsum("e,hea->ha", w, e)
            sd = jnp.sqrt(jnp.einsum("e,hea->ha", w, (e - mu[:, None]) ** 2))
            return (mu, jnp.clip(sd, cfg.min_std, cfg.max_std)), None

        eps = jax.random.normal(k2, (cfg.iterations, cfg.horizon, n_s, A))
        (mu, _), _ = jax.lax.scan(
            it, (jnp.zeros((cfg.horizon, A)), jnp.full((cfg.horizon, A), cfg.max_std)), eps
        )
        return mu[0]

    return lambda obs, key: mppi(net, obs, key)


def _median_ms(fn, repeats: int) -> float:
    return _interleaved_ms({"f": fn}, repeats)["f"]


def _interleaved_ms(fns: dict, repeats: int) -> dict[str, float]:
    """Median ms per function, calls alternating so that all see the same machine load."""
    for fn in fns.values():
        jax.block_until_ready(fn())  # compile / warm up
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t0)
    return {k: 1e3 * float(np.median(v)) for k, v in times.items()}


def bench_plan(name: str, repeats: int) -> dict:
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(1, OBS_DIM)), jnp.float32)
    baseline = minimal_mppi_factory(config.preset(name))
    key = jax.random.PRNGKey(0)
    fns = {}
    for form in ("none", "tdmpc2", "fowm"):
        cfg = config.preset(name, uncertainty=form)
        state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
        task = wm.task_vector(cfg, jnp.zeros(1, jnp.int32), jnp.zeros(1, jnp.int32))
        mean = jnp.zeros((1, cfg.horizon, ACT_DIM))
        first = jnp.zeros(1, bool)

        def ours(cfg=cfg, state=state, task=task, mean=mean, first=first):
            return plan(state.params, cfg, obs, task, mean, first, jnp.float32(1.0), key)

        fns[f"plan_ms/{form}"] = ours
        if form == "none":
            flops = matmul_flops(
                lambda p, o, c=cfg, t=task, m=mean, f=first: plan(p, c, o, t, m, f, 1.0, key),
                state.params, obs,
            )  # fmt: skip
    fns["plan_ms/minimal_mppi"] = lambda: baseline(obs[0], key)
    out = _interleaved_ms(fns, repeats)
    out["plan_overhead/none_vs_minimal"] = out["plan_ms/none"] / out["plan_ms/minimal_mppi"] - 1
    cfg = config.preset(name)
    dense = matmul_rate(cfg.num_samples, cfg.mlp_dim) / 1e9
    out["plan_matmul_gflop/none"] = flops / 1e9
    out["plan_matmul_gflop_per_s/none"] = flops / out["plan_ms/none"] / 1e6
    out[f"dense_gflop_per_s/{cfg.num_samples}x{cfg.mlp_dim}"] = dense
    out["ratio/plan rate vs dense layers/none"] = out["plan_matmul_gflop_per_s/none"] / dense
    return out


def make_update(cfg: config.TDMPC2Config):
    """(a call doing one update in place on random racing-shaped data, its matmul FLOPs)."""
    B, H = cfg.batch_size, cfg.horizon
    rng = np.random.default_rng(0)
    raw = {
        "obs": rng.normal(size=(B, H + 1, OBS_DIM)),
        "action": rng.uniform(-1, 1, (B, H, ACT_DIM)),
        "reward": rng.normal(size=(B, H)),
        "terminated": np.zeros((B, H)),
        "track_id": np.zeros(B, int),
        "source_id": np.zeros(B, int),
    }
    batch = agent.check_batch(raw, cfg, OBS_DIM, ACT_DIM)
    holder = [agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)]
    flops = matmul_flops(lambda s, b: agent.update_jit(s, cfg, b), holder[0], batch)

    def step():
        holder[0], metrics = agent.update_jit(holder[0], cfg, batch)
        return metrics

    return step, flops


def bench_update(name: str, batch_size: int, repeats: int) -> dict[str, float]:
    """Median ms of one update, its flop count and rate, and the dense-layer rate."""
    cfg = config.preset(name, batch_size=batch_size)
    step, flops = make_update(cfg)
    ms = _median_ms(step, repeats)
    rows = batch_size * (cfg.horizon + 1)
    dense = matmul_rate(rows, cfg.mlp_dim) / 1e9
    b = f"batch{batch_size}"
    return {
        f"update_ms/{b}": ms,
        f"update_matmul_gflop/{b}": flops / 1e9,
        f"update_matmul_gflop_per_s/{b}": flops / ms / 1e6,
        f"dense_gflop_per_s/{rows}x{cfg.mlp_dim}": dense,
        f"ratio/update rate vs dense layers/{b}": flops / ms / 1e6 / dense,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--batches", nargs="*", type=int, default=[256, 1024], help="none: skip")
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args()
    results = {
        "devices": str(jax.devices()),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    for name in args.presets:
        r = bench_plan(name, args.repeats)
        for b in args.batches:
            r.update(bench_update(name, b, max(3, args.repeats // 4)))
        results[name] = r
        print(name, json.dumps({k: round(v, 3) for k, v in r.items()}), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
