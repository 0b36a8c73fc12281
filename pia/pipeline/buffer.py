"""Stage A of Algorithm 1: generate the datasets and assemble the offline buffer B_offline.

Each dataset is one (source, track) pair: 'target' data from the target simulator (the
paper's Assetto Corsa datasets) and 'ode' data from the ODE (the synthetic datasets). Both
are generated through the same environment interface and stored in the same format
(Section 3.3), so learners see no difference except the source id. Existing datasets
(`buffer.datasets`: recorded AC data, `cli.py sac` output, an earlier run's datasets) join
B_offline as they are, after checks that they fit (layout, action semantics, source id).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pia.env.actions import ACTION_SEMANTICS
from pia.pipeline.config import ODE_ONLY, TARGET_ONLY, BufferConfig, RunConfig, parse_dataset
from pia.pipeline.fingerprint import dataset_record, describe_change, digest
from pia.pipeline.rundir import RunDir, config_digest, write_json_atomic
from pia.progress import Progress

if TYPE_CHECKING:
    from pia.store import DatasetMeta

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
    params: str = ""
    """Car parameter file (`buffer.ode_params`) for ODE datasets; '' = the nominal car."""
    generator: str = "driver"
    """'driver' or 'sac': who drives this dataset (`buffer.generator`)."""
    name: str = ""
    """Folder name under RUN/datasets/ (`dataset_name`)."""
    grip_range: tuple[float, float] = (1.0, 1.0)
    """Per-episode grip scale range (`buffer.ode_grip_range` for ODE datasets; (1, 1), the
    nominal car, for the target simulator's): EnvConfig.grip_scale_range."""

    def make_dynamics(self):
        """The registry name, or the dynamics object with the identified car of `params`."""
        if not self.params:
            return self.dynamics
        from pia.dynamics.registry import make_dynamics
        from pia.sysid.params_file import load_car_params

        return make_dynamics(self.dynamics, params=load_car_params(Path(self.params).expanduser()))


GENERATORS = {"driver": ("driver",), "sac": ("sac",), "sac+driver": ("sac", "driver")}
"""`buffer.generator` -> who drives the datasets of each (source, track), in order."""


def dataset_name(source: str, track: str, generator: str, combined: bool) -> str:
    """RUN/datasets/<source>-<track>, with '-driver' for the driver's dataset beside SAC's
    (`buffer.generator sac+driver`)."""
    return f"{source}-{track}" + ("-driver" if combined and generator == "driver" else "")


def dataset_names(source: str, track: str, buffer_generator: str) -> list[str]:
    """The dataset folders that `buffer.generator` makes for one (source, track)."""
    gens = GENERATORS[buffer_generator]
    return [dataset_name(source, track, g, len(gens) > 1) for g in gens]


def dataset_specs(cfg: BufferConfig) -> list[DatasetSpec]:
    """The datasets to generate: target-simulator then ODE tracks, for each generator of
    `cfg.generator` in turn (so the SAC datasets of 'sac+driver' are those of 'sac', seeds
    included)."""
    gens = GENERATORS[cfg.generator]
    specs = []
    nominal = (1.0, 1.0)
    for gen in gens:
        for source, tracks, dyn, frac, params, grip in (
            ("target", cfg.sim_tracks, "target", cfg.sim_fraction, "", nominal),
            ("ode", cfg.ode_tracks, cfg.ode_dynamics, cfg.ode_fraction, cfg.ode_params,
             cfg.ode_grip_range),
        ):  # fmt: skip
            for t in tracks:
                name = dataset_name(source, t, gen, len(gens) > 1)
                specs.append(DatasetSpec(source, t, dyn, frac, params, gen, name, grip))
    return specs


@dataclass(frozen=True)
class ExternalDataset:
    """An entry of `buffer.datasets`, resolved and checked from its manifest."""

    path: Path
    """Absolute path (relative entries are resolved against the working directory)."""
    fraction: float
    meta: DatasetMeta
    episodes: int
    """Committed episodes when it was read."""


def external_datasets(cfg: BufferConfig) -> list[ExternalDataset]:
    """The datasets of `buffer.datasets`, in order, each read from its manifest (cheap) and
    checked by `check_external`; a missing one is a FileNotFoundError naming the fix."""
    from pia.store.schema import MANIFEST, read_manifest

    out, seen = [], {}
    for entry in cfg.datasets:
        given, fraction = parse_dataset(entry)
        path = Path(given).expanduser().resolve()
        if not (path / MANIFEST).is_file():
            path = _minari_store(given, entry, path)
        if path in seen:
            raise ValueError(
                f"buffer.datasets: {entry!r} and {seen[path]!r} are the same dataset {path}; "
                "list it once (use its fraction for less of it)"
            )
        seen[path] = entry
        meta, counts, _ = read_manifest(path)
        check_external(path, meta, counts.episodes, fraction)
        out.append(ExternalDataset(path, fraction, meta, counts.episodes))
    return out


def _minari_store(given: str, entry: str, path: Path) -> Path:
    """The store copy of a Minari dataset named by a `buffer.datasets` entry (a dataset
    directory or a local Minari id: imported once into the cache of pia.interop.minari, with
    the same checks), else the FileNotFoundError of a path that is no dataset at all."""
    from pia.store.schema import MANIFEST

    is_minari_dir = any((d / "metadata.json").is_file() for d in (path / "data", path))
    if is_minari_dir or not path.exists():  # a Minari directory, or perhaps a Minari id
        try:
            from pia.interop.minari import open_external_dataset

            return open_external_dataset(path if is_minari_dir else given).resolve()
        except ImportError as err:
            if is_minari_dir:
                raise ValueError(f"buffer.datasets: {path} (from {entry!r}): {err}") from None
        except FileNotFoundError:
            if is_minari_dir:
                raise
    raise FileNotFoundError(
        f"buffer.datasets: {path} (from {entry!r}) is not a pia dataset (no {MANIFEST}) nor a "
        f"Minari dataset; fix the path (relative paths are relative to the working directory "
        f"{Path.cwd()}) or drop the entry"
    )


def check_external(path: Path, meta: DatasetMeta, episodes: int, fraction: float = 1.0) -> None:
    """Refuse a dataset that cannot join B_offline, with a ValueError naming the dataset, what
    was found and what the pipeline expects."""
    from pia.env.observation import LAYOUT_NAME, OBS_DIM

    found = (meta.obs_layout, meta.obs_dim, meta.act_dim)
    if found != (LAYOUT_NAME, OBS_DIM, 3):
        raise ValueError(
            f"buffer.datasets: {path} has observation layout {meta.obs_layout!r} "
            f"(obs_dim {meta.obs_dim}, act_dim {meta.act_dim}); the pipeline needs "
            f"{LAYOUT_NAME!r} (obs_dim {OBS_DIM}, act_dim 3, pia.env.observation): convert "
            "the observations or drop the entry"
        )
    if meta.action_semantics != ACTION_SEMANTICS:
        raise ValueError(
            f"buffer.datasets: {path} has action semantics {meta.action_semantics!r}; the "
            f"pipeline's datasets and planner use {ACTION_SEMANTICS!r}: convert the actions "
            "or drop the entry"
        )
    if meta.source_id not in SOURCES:
        raise ValueError(
            f"buffer.datasets: {path} has source_id {meta.source_id!r}; allowed: "
            f"{list(SOURCES)} (simulator or Assetto Corsa data: 'target', synthetic: 'ode')"
        )
    if episodes < 1:
        raise ValueError(
            f"buffer.datasets: {path} holds no committed episodes; record some or drop the entry"
        )
    if round(fraction * episodes) < 1:
        raise ValueError(
            f"buffer.datasets: fraction {fraction:g} of the {episodes} episodes of {path} "
            "keeps none; raise the fraction"
        )


def track_vocab(cfg: RunConfig) -> list[str]:
    """Every track of the experiment (generated datasets, `buffer.datasets`, the finetuning
    track), sorted (one-hot slots, fixed before pretraining). Reads the manifests of
    `buffer.datasets` for their track ids: a missing or unfit one raises here. Methods
    without ODE data (`TARGET_ONLY`) leave out `buffer.ode_tracks` and the ODE entries of
    `buffer.datasets`, as a run with those lists empty would."""
    sources = offline_sources(cfg)
    external = [e.meta.track_id for e in external_datasets(cfg.buffer)
                if e.meta.source_id in sources]  # fmt: skip
    ode = cfg.buffer.ode_tracks if "ode" in sources else ()
    tracks = [*cfg.buffer.sim_tracks, *ode, *external, cfg.finetune.track]
    return sorted(set(tracks))


def obs_masks(cfg: RunConfig) -> dict[str, np.ndarray]:
    """The samplers' `obs_masks` of `buffer.ode_signal` (Appendix F.4): {'ode': channels
    zeroed in ODE samples}, empty for 'all'."""
    from pia.env.observation import DYNAMICS_INDICES, GEOMETRY_INDICES

    hidden = {"all": None, "geometry": DYNAMICS_INDICES, "dynamics": GEOMETRY_INDICES}
    channels = hidden[cfg.buffer.ode_signal]
    return {} if channels is None else {"ode": channels}


def offline_sources(cfg: RunConfig) -> tuple[str, ...]:
    """The source ids of B_offline that `cfg.method` trains on: the target simulator alone
    for `TARGET_ONLY` methods (the paper's "AC datasets"), the ODE alone for `ODE_ONLY` ones
    (SAC + ODE's warm start), else both."""
    if cfg.method in ODE_ONLY:
        return ("ode",)
    return ("target",) if cfg.method in TARGET_ONLY else SOURCES


def _driver_policy(core, b: BufferConfig):
    """The reference driver on every car, plus Gaussian action noise, single random actions
    and occasional bursts of random actions (the documented fast alternative to SAC data).

    With a grip family (`buffer.ode_grip_range`) the driver is not told the episode's grip:
    it drives every episode as on the nominal car (its speed profile and traction limit
    assume grip 1). Its actions are then a function of what it observes, as any policy's
    are, so they carry no hint of the hidden grip that a learner could read instead of the
    dynamics; on low grip it drives nearer the limit, on high grip further from it (its mu
    of 1.05 leaves a margin: from a standing start it still laps the oval and redwood at
    grip 0.8, measured). SAC, the paper's generator, likewise learns one policy over the
    whole family."""
    from pia.env.driver import DriverConfig, ReferenceDriver

    driver = ReferenceDriver(core.track, DriverConfig(lookahead_floor_m=b.driver_lookahead_floor_m))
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

    from pia.collect import collect, racing_episode_params, racing_meta
    from pia.store import Dataset, DatasetWriter

    b = cfg.buffer
    done = Dataset.open(path).num_episodes if (path / "manifest.json").exists() else 0
    if spec.generator == "sac":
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
            dynamics=spec.make_dynamics(),
            config=cfg.data_env(mode, spec.grip_range),
        )
        try:
            core = env.core
            policy = (
                f"reference_driver+noise{b.driver_noise}+random{b.random_action_prob}"
                f"+bursts{b.burst_prob}x{b.burst_steps}"
                + (f"+floor{b.driver_lookahead_floor_m}m" if b.driver_lookahead_floor_m else "")
            )
            meta = racing_meta(env, spec.source, policy, seed, track_id=spec.track)
            with DatasetWriter(path, meta) as writer:
                out = collect(env, _driver_policy(core, b), writer, num_episodes=n,
                              seed=seed + stats["episodes"],
                              episode_params=racing_episode_params(env))  # fmt: skip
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
        dynamics=spec.make_dynamics(),
        config=cfg.data_env("mixed", spec.grip_range),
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


def generate_datasets(
    work: list[tuple[Path, DatasetSpec, int]], cfg: RunConfig, jobs: int = 1, on_done=None
) -> list[dict]:
    """Generate (or finish) each (path, spec, seed) of `work`; their stats in that order.

    jobs = 1 generates them one after another in this process. jobs > 1 runs up to `jobs`
    of them at once, each in a fresh process (spawn: JAX does not survive a fork); a
    dataset's content depends only on its spec and seed, so the result is the same
    dataset, byte for byte (tests/test_pipeline_parallel.py). The workers' progress bars
    print lines (no redraw), prefixed with their dataset. There a dataset that fails does not
    stop the others (what every dataset committed is kept either way); the first failure is
    raised, naming its dataset, once all have ended. `on_done(path, stats)` runs as each one
    finishes."""
    if jobs < 1:
        raise ValueError(f"jobs {jobs}: give 1 or more")
    stats: list[dict | None] = [None] * len(work)
    with Progress(len(work), "build-buffer", enabled=bool(work)) as bar:

        def done(i: int, result: dict) -> None:
            stats[i] = result
            if on_done:
                on_done(work[i][0], result)
            bar.update(1, dataset=work[i][0].name)

        if jobs == 1 or len(work) <= 1:
            for i, (path, spec, seed) in enumerate(work):
                done(i, generate_dataset(path, spec, cfg, seed=seed))
            return stats
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        errors = []
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(jobs, len(work)), mp_context=ctx,
                                 initializer=_worker_init) as pool:  # fmt: skip
            futures = {pool.submit(generate_dataset, path, spec, cfg, seed): i
                       for i, (path, spec, seed) in enumerate(work)}  # fmt: skip
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    result = fut.result()
                except Exception as err:  # noqa: BLE001 (re-raised below, after the others)
                    errors.append((i, err))
                    continue
                done(i, result)
        if errors:
            i, err = min(errors, key=lambda e: e[0])
            others = f" ({len(errors) - 1} more failed)" if len(errors) > 1 else ""
            raise RuntimeError(f"dataset {work[i][0]}: generation failed: {err}{others}") from err
    return stats


class _LineStream:
    """stderr of a worker process: the same file, reported as no terminal, so that
    pia.progress prints lines instead of redrawing over the other workers' bars."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def isatty(self) -> bool:
        return False

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _worker_init() -> None:
    import sys

    sys.stderr = _LineStream(sys.stderr)


def build_buffer(run: RunDir, cfg: RunConfig, jobs: int = 1) -> list[dict]:
    """Check the datasets of `buffer.datasets`, generate every dataset of `cfg.buffer` that
    is not complete yet, then write RUN/buffer.json listing B_offline (path, source, track,
    fraction, and what was committed: episodes, transitions, fingerprint; generated paths
    relative to the run root, `buffer.datasets` ones absolute with "external": true).

    `jobs` > 1 generates up to that many datasets at once, each in its own process
    (`generate_datasets`); every dataset has its own seed, so the datasets are the same.

    Once buffer.json exists the stage is done: a rerun checks that every dataset still
    holds what it records (`verify_buffer`) and returns its entries, never rewriting it."""
    if run.buffer_path.exists():
        return verify_buffer(run)
    specs = dataset_specs(cfg.buffer)
    externals = _open_externals(run, specs, cfg.buffer)
    if not specs and not externals:
        raise ValueError(
            "buffer: no datasets configured (set buffer.sim_tracks, buffer.ode_tracks or "
            "buffer.datasets)"
        )
    work = [(run.datasets / spec.name, spec, cfg.seed * 1000 + 100 * i)
                 for i, spec in enumerate(specs)]  # fmt: skip

    def log(path: Path, stats: dict) -> None:
        run.log({"stage": "build-buffer", "dataset": path.name, **_numeric(stats)})

    generate_datasets(work, cfg, jobs, on_done=log)
    entries = [
        {
            "path": str(path.relative_to(run.root)),
            "source": spec.source,
            "track": spec.track,
            "dynamics": spec.dynamics,
            "fraction": spec.fraction,
            **dataset_record(path),
        }
        for path, spec, _ in work
    ]
    for ext, ds in externals:
        stats = {"external": True, "episodes": ds.num_episodes, "transitions": ds.num_transitions}
        run.log({"stage": "build-buffer", "dataset": str(ext.path), **_numeric(stats)})
        entries.append(
            {
                "path": str(ext.path),
                "external": True,
                "source": ds.meta.source_id,
                "track": ds.meta.track_id,
                "dynamics": ds.meta.dynamics,
                "fraction": ext.fraction,
                **dataset_record(ext.path),
            }
        )
    blob = {"datasets": entries, "config_sha256": config_digest(cfg)}
    write_json_atomic(run.buffer_path, blob)
    return entries


def _open_externals(run: RunDir, specs: list[DatasetSpec], b: BufferConfig) -> list:
    """[(ExternalDataset, Dataset)]: each of `buffer.datasets` checked from its manifest
    (`external_datasets`) and opened (every field file validated), before any generation
    starts."""
    from pia.store import Dataset

    generated = {(run.datasets / s.name).resolve() for s in specs}
    out = []
    for ext in external_datasets(b):
        if ext.path in generated:
            raise ValueError(
                f"buffer.datasets: {ext.path} is generated by this run already; drop the entry"
            )
        out.append((ext, Dataset.open(ext.path)))
    return out


def _numeric(stats: dict) -> dict:
    return {f"data/{k}": v for k, v in stats.items() if isinstance(v, int | float | bool)}


def _entry_path(run: RunDir, entry: dict) -> Path:
    return Path(entry["path"]) if entry.get("external", False) else run.root / entry["path"]


def read_buffer(run: RunDir) -> list[dict]:
    """The entries of RUN/buffer.json; clear errors if it is missing or damaged."""
    if not run.buffer_path.exists():
        raise FileNotFoundError(
            f"{run.buffer_path} not found: run `cli.py build-buffer --run-dir {run.root}` first"
        )
    entries = run.read_json(run.buffer_path).get("datasets")
    keys = {"path", "fraction"}
    if not isinstance(entries, list) or not all(
        isinstance(e, dict) and keys <= set(e) for e in entries
    ):
        raise ValueError(
            f"{run.buffer_path}: 'datasets' must be a list of objects with {sorted(keys)}; "
            "the file is damaged: restore it, or delete it and rerun build-buffer"
        )
    return entries


def verify_buffer(run: RunDir) -> list[dict]:
    """The entries of buffer.json after checking that each dataset exists and still holds
    what build-buffer recorded (committed counts and content fingerprint, pia.pipeline.
    fingerprint): a stage never trains on episodes that buffer.json does not list."""
    entries = read_buffer(run)
    for entry in entries:
        external = bool(entry.get("external", False))
        path = _entry_path(run, entry)
        if not (path / "manifest.json").exists():
            hint = " (a buffer.datasets entry: restore it, or use a new --run-dir)"
            raise FileNotFoundError(
                f"dataset {path} listed in buffer.json is missing{hint if external else ''}"
            )
        if "fingerprint" not in entry:  # recorded before fingerprints existed
            continue
        change = describe_change(path, entry, dataset_record(path))
        if change is not None:
            raise ValueError(
                f"B_offline changed since build-buffer: {change}. {run.buffer_path} lists "
                "what the run consumed; restore the dataset as it was, or use a new --run-dir "
                "(copy the data to a new folder to add episodes)"
            )
    return entries


def buffer_digest(run: RunDir) -> str:
    """Names the B_offline of buffer.json (its entries); checkpoints record it."""
    return digest(read_buffer(run))


def open_offline(run: RunDir, seed: int, sources: tuple[str, ...] = SOURCES) -> list:
    """The datasets of B_offline as listed in RUN/buffer.json (verified by `verify_buffer`),
    each sub-sampled to its fraction (by whole episodes, seeded by its place in buffer.json,
    so every method draws the same episodes); only those whose source id is in `sources`.
    Paths are relative to the run root, or absolute for entries marked "external"."""
    from pia.store import Dataset, subsample

    out = []
    for i, entry in enumerate(verify_buffer(run)):
        ds = Dataset.open(_entry_path(run, entry))
        if ds.meta.source_id not in sources:
            continue
        frac = float(entry["fraction"])
        out.append(ds if frac >= 1.0 else subsample(ds, frac, seed=seed + i))
    if not out:
        raise ValueError(
            f"{run.buffer_path} holds no dataset with source id in {list(sources)}: this "
            "method needs them (target-simulator data: --buffer.sim_tracks or buffer.datasets)"
        )
    return out
