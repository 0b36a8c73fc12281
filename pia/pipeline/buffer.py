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

import pia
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


def _meta(spec: DatasetSpec, cfg: RunConfig, policy: str, seed: int, dynamics) -> object:
    from pia.env.observation import LAYOUT_NAME
    from pia.store import DatasetMeta

    return DatasetMeta(
        obs_layout=LAYOUT_NAME,
        obs_dim=125,
        act_dim=3,
        action_semantics="acgym-delta-v1",
        track_id=spec.track,
        source_id=spec.source,
        surface="optimal",
        dynamics=spec.dynamics,
        dynamics_digest=dynamics.params_digest(),
        policy=policy,
        seed=seed,
        code_version=pia.__version__,
    )


def _driver_policy(vec_env, noise_std: float):
    """The reference driver on every car of the vector env, plus Gaussian action noise."""
    from pia.env.driver import ReferenceDriver

    core = vec_env.core
    driver = ReferenceDriver(core.track)

    def policy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        action = driver.act(core)
        action = action + noise_std * rng.standard_normal(action.shape)
        return np.clip(action, -1.0, 1.0)

    return policy


def generate_dataset(path: Path, spec: DatasetSpec, cfg: RunConfig, seed: int) -> dict:
    """Generate (or finish generating) one dataset; episodes already committed are kept."""
    import gymnasium

    from pia.collect import collect
    from pia.store import Dataset, DatasetWriter

    b = cfg.buffer
    env = gymnasium.make_vec(
        "pia/Racing-v0",
        num_envs=b.num_envs,
        vectorization_mode="vector_entry_point",
        track=spec.track,
        dynamics=spec.dynamics,
        max_episode_steps=b.max_episode_steps,
        start="random",
    )
    try:
        core = env.unwrapped.core if hasattr(env, "unwrapped") else env.core
        done = Dataset.open(path).num_episodes if (path / "manifest.json").exists() else 0
        todo = b.episodes - done
        if todo <= 0:
            return {"episodes": done, "skipped": True}
        policy_name = f"reference_driver+noise{b.driver_noise}"
        if b.generator == "sac":
            return _generate_sac(path, spec, cfg, seed, env)
        meta = _meta(spec, cfg, policy_name, seed, core.dynamics)
        with DatasetWriter(path, meta) as writer:
            stats = collect(
                env,
                _driver_policy(env.unwrapped if hasattr(env, "unwrapped") else env, b.driver_noise),
                writer,
                num_episodes=todo,
                seed=seed + done,
            )
        return stats
    finally:
        env.close()


def _generate_sac(path: Path, spec: DatasetSpec, cfg: RunConfig, seed: int, env) -> dict:
    """The paper's generator: SAC trained on this track and dynamics, every transition logged."""
    from pia.sac.train import generate_dataset as sac_generate

    return sac_generate(path, env, steps=cfg.buffer.sac_steps, seed=seed, meta_source=spec.source)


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
