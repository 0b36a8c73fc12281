"""Stage B of Algorithm 1: offline TD-MPC2 pretraining on B_offline, resumable.

Every `checkpoint_every` updates the agent state (params, optimiser states, RNG key,
running scale, step) and the sampler's RNG state are written to
RUN/checkpoints/pretrain-latest; a rerun continues from there with the same batches it
would have drawn (bit-identical on the same machine).
"""

from __future__ import annotations

import time

import jax
import numpy as np

from pia.pipeline.buffer import SOURCES, open_offline, track_vocab
from pia.pipeline.config import RunConfig
from pia.pipeline.rundir import RunDir
from pia.progress import Progress

OBS_DIM, ACT_DIM = 125, 3


def agent_config(cfg: RunConfig):
    """The TDMPC2Config of this run: preset + the paper's switches + one-hot slots."""
    from pia.tdmpc2.config import preset

    a = cfg.agent
    base = preset(a.preset)
    changes = dict(
        uncertainty=a.uncertainty,
        task_conditioning=a.task_conditioning,
        batch_size=a.batch_size,
        num_samples=a.num_samples,
        iterations=a.iterations,
        discount=a.discount,
        num_tracks=len(track_vocab(cfg)),
        num_sources=len(SOURCES),
    )
    changes["num_elites"] = min(base.num_elites, a.num_samples)
    changes["num_pi_trajs"] = min(base.num_pi_trajs, a.num_samples - 1)
    return base.replace(**changes)


def rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def rng_from_state(state: dict) -> np.random.Generator:
    rng = np.random.default_rng()
    rng.bit_generator.state = state
    return rng


def sequence_sampler(datasets, cfg: RunConfig, horizon: int):
    from pia.store import SequenceSampler

    return SequenceSampler(
        datasets, horizon, track_vocab=track_vocab(cfg), source_vocab=list(SOURCES)
    )


def pretrain(run: RunDir, cfg: RunConfig) -> dict:
    """Run N_pre updates on batches from B_offline (Algorithm 1 lines 8-11)."""
    from pia.tdmpc2 import agent

    tcfg = agent_config(cfg)
    sampler = sequence_sampler(open_offline(run, cfg.seed), cfg, tcfg.horizon)
    latest = run.checkpoints / "pretrain-latest"
    final = run.checkpoints / "pretrained"
    if (final.with_suffix(".json")).exists():
        return {"resumed": "done", "steps": cfg.pretrain.steps}
    if latest.with_suffix(".json").exists():
        state, _ = agent.load(latest)
        from pia import checkpoint

        rng = rng_from_state(checkpoint.load_meta(latest)["sampler_rng"])
    else:
        state = agent.init(jax.random.PRNGKey(cfg.seed), tcfg, OBS_DIM, ACT_DIM)
        rng = np.random.default_rng(cfg.seed + 1)
    start = int(state.step)
    p = cfg.pretrain
    t0 = time.perf_counter()
    with Progress(p.steps, "pretrain", initial=start) as bar:
        for step in range(start + 1, p.steps + 1):
            batch = sampler.sample(rng, tcfg.batch_size)
            state, info = agent.update(state, tcfg, batch)
            if step % p.log_every == 0 or step == p.steps:
                info = {k: float(v) for k, v in info.items()}
                run.log({"stage": "pretrain", "step": step, **_ns("train", info)})
                shown = {k.split("/")[-1]: info[k] for k in ("train/wm_loss", "train/pi_q_mean")
                         if k in info}  # fmt: skip
                bar.update(step - bar.count, **shown)
            if step % p.checkpoint_every == 0 or step == p.steps:
                agent.save(latest, state, tcfg, {"sampler_rng": rng_state(rng)})
    agent.save(final, state, tcfg, {"sampler_rng": rng_state(rng), "stage": "pretrained"})
    return {"steps": p.steps, "wall_s": time.perf_counter() - t0}


def _ns(prefix: str, info: dict) -> dict:
    return {k if "/" in k else f"{prefix}/{k}": v for k, v in info.items()}
