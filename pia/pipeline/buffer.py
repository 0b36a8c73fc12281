"""Stage A of Algorithm 1: generate the datasets and assemble the offline buffer B_offline.

Each dataset is one (source, track) pair: 'target' data from the target simulator (the
paper's Assetto Corsa datasets) and 'ode' data from the ODE (the synthetic datasets). Both
are generated through the same environment interface and stored in the same format
(Section 3.3), so learners see no difference except the source id.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pia.pipeline.config import BufferConfig, RunConfig
from pia.pipeline.rundir import RunDir, write_json_atomic
from pia.progress import Progress

SOURCES = ("ode", "target")
"""Source-id vocabulary: index 0 = ODE (synthetic), 1 = target simulator (Section 3.4)."""


@dataclass(frozen=True)
class DatasetSpec:
    source: str
    """'ode' or 'target'."""
    track: str
    dynamics: str
    """Dynamics model name of pia.dynamics.registry."""
    fraction: float
    """Share of the dataset's episodes used in B_offline (Appendix F.7)."""


def dataset_specs(cfg: BufferConfig) -> list[DatasetSpec]:
    sims = [DatasetSpec("target", t, "target", cfg.sim_fraction) for t in cfg.sim_tracks]
    odes = [DatasetSpec("ode", t, cfg.ode_dynamics, cfg.ode_fraction) for t in cfg.ode_tracks]
    return sims + odes


def track_vocab(cfg: RunConfig) -> list[str]:
    """Every track of the experiment, train and test, in a fixed order (one-hot slots)."""
    tracks = [*cfg.buffer.sim_tracks, *cfg.buffer.ode_tracks, cfg.finetune.track]
    return sorted(set(tracks))


def _driver_policy(core, b: BufferConfig):
    """The reference driver on every car, plus Gaussian action noise, single random actions
    and occasional bursts of random actions (the documented fast alternative to SAC data)."""
    from pia.env.driver import ReferenceDriver

    driver = ReferenceDriver(core.track)
    burst_left = np.zeros(core.num_cars, int)
    burst_action = np.zeros((core.num_cars, 3))

    def policy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        action = driver.act(core) + b.driver_noise * rng.standard_normal((core.num_cars, 3))
        start = (burst_left == 0) & (rng.random(core.num_cars) < b.burst_prob)
        burst_left[start] = b.burst_steps
        burst_action[start] = rng.uniform(-1.0, 1.0, (int(start.sum()), 3))
        bursting = burst_left > 0
        action[bursting] = burst_action[bursting]
        single = ~bursting & (rng.random(core.num_cars) < b.random_action_prob)
        action[single] = rng.uniform(-1.0, 1.0, (int(single.sum()), 3))
        burst_left[bursting] -= 1
        return np.clip(action, -1.0, 1.0)

    return policy


def _episode_plan(b: BufferConfig, done: int) -> list[tuple[str, int]]:
    """[(start mode, episodes)] still to generate, line starts first."""
    n_line = round(b.episodes * b.line_start_fraction)
    plan = [("line", n_line - min(done, n_line)), ("random", b.episodes - max(done, n_line))]
    return [(mode, n) for mode, n in plan if n > 0]


def generate_dataset(path: Path, spec: DatasetSpec, cfg: RunConfig, seed: int) -> dict:
    """Generate (or finish generating) one dataset; episodes already committed are kept."""
    import gymnasium

    from pia.collect import collect, racing_meta
    from pia.store import Dataset, DatasetWriter

    b = cfg.buffer
    done = Dataset.open(path).num_episodes if (path / "manifest.json").exists() else 0
    if b.generator == "sac":
        return _generate_sac(path, spec, cfg, seed)
    plan = _episode_plan(b, done)
    if not plan:
        return {"episodes": done, "skipped": True}
    stats = {"episodes": done, "transitions": 0}
    for mode, n in plan:
        env = gymnasium.make_vec(
            "pia/Racing-v0",
            num_envs=min(b.num_envs, n),
            vectorization_mode="vector_entry_point",
            track=spec.track,
            dynamics=spec.dynamics,
            max_episode_steps=b.max_episode_steps,
            start=mode,
        )
        try:
            core = env.core
            policy = (
                f"reference_driver+noise{b.driver_noise}+random{b.random_action_prob}"
                f"+bursts{b.burst_prob}x{b.burst_steps}"
            )
            meta = racing_meta(env, spec.source, policy, seed, track_id=spec.track)
            with DatasetWriter(path, meta) as writer:
                out = collect(env, _driver_policy(core, b), writer, num_episodes=n,
                              seed=seed + stats["episodes"])  # fmt: skip
        finally:
            env.close()
        stats["episodes"] += out["episodes"]
        stats["transitions"] += out["transitions"]
    return stats


def _generate_sac(path: Path, spec: DatasetSpec, cfg: RunConfig, seed: int) -> dict:
    """The paper's generator (Sec. 4.1): SAC trained from scratch on this track and dynamics,
    every finished episode logged; resumable through its own checkpoint."""
    import gymnasium

    from pia import checkpoint
    from pia.sac.train import generate_dataset as sac_generate

    b = cfg.buffer
    ckpt = path.parent / f"{path.name}.sac"
    if ckpt.with_suffix(".json").exists():
        if int(checkpoint.load_meta(ckpt).get("env_steps", 0)) >= b.sac_steps:
            return {"skipped": True}
    env = gymnasium.make_vec(
        "pia/Racing-v0",
        num_envs=b.num_envs,
        vectorization_mode="vector_entry_point",
        track=spec.track,
        dynamics=spec.dynamics,
        max_episode_steps=b.max_episode_steps,
        start="mixed",
        mixed_line_prob=b.line_start_fraction,
    )
    try:
        return sac_generate(
            path,
            env,
            steps=b.sac_steps,
            seed=seed,
            meta_source=spec.source,
            track_id=spec.track,
            checkpoint_path=ckpt,
        )
    finally:
        env.close()


def build_buffer(run: RunDir, cfg: RunConfig) -> list[dict]:
    """Generate every dataset of `cfg.buffer` that is not complete yet, then write
    RUN/buffer.json listing B_offline (path, source, track, fraction)."""
    specs = dataset_specs(cfg.buffer)
    if not specs:
        raise ValueError("buffer: no datasets configured (set buffer.sim_tracks/ode_tracks)")
    entries = []
    with Progress(len(specs), "build-buffer") as bar:
        for i, spec in enumerate(specs):
            path = run.dataset(spec.source, spec.track)
            stats = generate_dataset(path, spec, cfg, seed=cfg.seed * 1000 + 100 * i)
            run.log({"stage": "build-buffer", "dataset": path.name, **_numeric(stats)})
            entries.append(
                {
                    "path": str(path.relative_to(run.root)),
                    "source": spec.source,
                    "track": spec.track,
                    "dynamics": spec.dynamics,
                    "fraction": spec.fraction,
                }
            )
            bar.update(1, dataset=path.name)
    write_json_atomic(run.buffer_path, {"datasets": entries})
    return entries


def _numeric(stats: dict) -> dict:
    return {f"data/{k}": v for k, v in stats.items() if isinstance(v, int | float | bool)}


def open_offline(run: RunDir, seed: int) -> list:
    """The datasets of B_offline as listed in RUN/buffer.json, each sub-sampled to its
    fraction (by whole episodes, seeded); clear error if the buffer was not built."""
    import json

    from pia.store import Dataset, subsample

    if not run.buffer_path.exists():
        raise FileNotFoundError(
            f"{run.buffer_path} not found: run `cli.py build-buffer --run-dir {run.root}` first"
        )
    out = []
    for i, entry in enumerate(json.loads(run.buffer_path.read_text())["datasets"]):
        path = run.root / entry["path"]
        if not (path / "manifest.json").exists():
            raise FileNotFoundError(f"dataset {path} listed in buffer.json is missing")
        ds = Dataset.open(path)
        frac = float(entry["fraction"])
        out.append(ds if frac >= 1.0 else subsample(ds, frac, seed=seed + i))
    return out
