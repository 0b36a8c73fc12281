"""Minari export and import of store datasets (the optional `minari` extra).

A store dataset (reference/store.md) maps onto a Minari dataset episode by episode:

| store                                    | Minari (per episode)                       |
|------------------------------------------|--------------------------------------------|
| obs rows o_0 .. o_T (T + 1, D) float32   | observations (T + 1, D)                    |
| action (T, A) float32                    | actions (T, A)                             |
| reward (T,) float32                      | rewards (T,)                               |
| episode_terminated, episode_truncated    | terminations, truncations (T,): last step  |
| DatasetMeta (track, source, layout, ...) | metadata["pia_meta"] (JSON)                |

The env spec is `pia/Racing-v0` with the dataset's track, dynamics and surface as kwargs, so
`MinariDataset.recover_environment()` rebuilds the env (pia installed; a TUMFTM track needs
$PIA_TRACKS_DIR). Importing runs the checks of `buffer.datasets` (pia.pipeline.buffer
.check_external) before anything is written, and store -> Minari -> store is bit-identical.
Minari stores HDF5 (its default format); nothing is unpickled.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

MINARI_SUPPORTED = ("0.5.4", "0.6")
"""(lowest supported, first unsupported) minari release: the `minari` extra of pyproject.toml."""
ENV_ID = "pia/Racing-v0"
META_KEY = "pia_meta"
"""Minari metadata key holding the store's DatasetMeta (DatasetMeta.to_json())."""
FORMAT_KEY = "pia_format"
FORMAT = "pia-store/1"
BATCH_TRANSITIONS = 1 << 20
"""Episodes are handed to Minari in batches of about this many transitions (bounded RAM)."""
CACHE_ENV = "PIA_CACHE_DIR"


def _minari():
    """The minari module, version-checked; a clear error when the extra is not installed."""
    try:
        import minari
    except ImportError as err:
        raise ImportError(
            f"Minari datasets need the minari extra: pip install 'pia[minari]' ({err})"
        ) from None
    import pia

    pia.check_version("minari", *MINARI_SUPPORTED)
    return minari


@contextlib.contextmanager
def _datasets_root(root: str | Path | None) -> Iterator[None]:
    """Point Minari at `root` (its $MINARI_DATASETS_PATH) for the duration; None: unchanged."""
    if root is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).expanduser().resolve())
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def default_name(meta) -> str:
    """The Minari id of a dataset: pia/<track>-<source>-v0."""
    return f"pia/{meta.track_id}-{meta.source_id}-v0"


def env_spec(meta):
    """The gymnasium EnvSpec of pia/Racing-v0 with the dataset's track, dynamics, surface."""
    import gymnasium

    import pia  # noqa: F401  (registers pia/Racing-v0)

    kwargs = {"track": meta.track_id, "surface": meta.surface}
    if meta.dynamics:
        kwargs["dynamics"] = meta.dynamics
    return dataclasses.replace(gymnasium.spec(ENV_ID), kwargs=kwargs)


def _episode_buffers(ds, first: int, stop: int) -> list:
    """Minari EpisodeBuffers of store episodes [first, stop)."""
    from minari.data_collector import EpisodeBuffer

    out = []
    for i in range(first, stop):
        ep = ds.episode(i)
        steps = len(ep["reward"])
        term, trunc = np.zeros(steps, bool), np.zeros(steps, bool)
        term[-1], trunc[-1] = ep["terminated"], ep["truncated"]
        out.append(
            EpisodeBuffer(
                id=i,
                observations=np.array(ep["obs"]),
                actions=np.array(ep["action"]),
                rewards=np.array(ep["reward"]),
                terminations=term,
                truncations=trunc,
            )
        )
    return out


def _batches(ds) -> Iterator[tuple[int, int]]:
    """[first, stop) episode ranges of about BATCH_TRANSITIONS transitions each."""
    lengths = ds.episodes.length
    first = 0
    while first < len(lengths):
        stop = first + 1
        total = int(lengths[first])
        while stop < len(lengths) and total + int(lengths[stop]) <= BATCH_TRANSITIONS:
            total += int(lengths[stop])
            stop += 1
        yield first, stop
        first = stop


def export_minari(
    path: str | Path,
    name: str | None = None,
    minari_root: str | Path | None = None,
    with_env: bool = True,
    author: str | None = None,
) -> Path:
    """Write the store dataset at `path` as the Minari dataset `name` (default
    pia/<track>-<source>-v0) under `minari_root` (default: Minari's, $MINARI_DATASETS_PATH
    or ~/.minari/datasets). `with_env=False` stores the spaces without an env spec (a track
    that load_track cannot rebuild). Returns the Minari dataset directory."""
    minari = _minari()
    from pia.env.racing import action_space, observation_space
    from pia.store import Dataset

    ds = Dataset.open(path)
    meta = ds.meta
    if ds.num_episodes < 1:
        raise ValueError(f"{path}: no committed episodes to export")
    if meta.episode_params:
        raise ValueError(
            f"{path}: records {list(meta.episode_params)} per episode (meta.episode_params, "
            "e.g. an ODE grip family), which this Minari export has no place for and would "
            "drop; not exported"
        )
    name = name or default_name(meta)
    spec = env_spec(meta) if with_env else None
    if spec is not None:
        try:
            spec.make().close()  # Minari builds it too: fail here with the reason
        except Exception as err:
            raise ValueError(
                f"{path}: cannot build {ENV_ID} with {spec.kwargs} ({err}); fix the track "
                "(e.g. set PIA_TRACKS_DIR) or export without the env spec (--no-env)"
            ) from err
    description = (
        f"pia store dataset: track {meta.track_id}, source {meta.source_id}, policy "
        f"{meta.policy or '-'}. Observations: layout {meta.obs_layout} ({meta.obs_dim} "
        f"channels, pia.env.observation.LAYOUT); actions: {meta.action_semantics} "
        f"({meta.act_dim} channels, pia.env.actions). Full store metadata in "
        f"metadata['{META_KEY}']."
    )
    with _datasets_root(minari_root):
        batches = _batches(ds)
        first, stop = next(batches)
        out = minari.create_dataset_from_buffers(
            dataset_id=name,
            buffer=_episode_buffers(ds, first, stop),
            env=spec,
            algorithm_name=meta.policy or None,
            author=author,
            observation_space=observation_space(),
            action_space=action_space(),
            description=description,
            requirements=["pia"],
            data_format="hdf5",
        )
        for first, stop in batches:
            out.update_dataset_from_buffer(_episode_buffers(ds, first, stop))
        out.storage.update_metadata({META_KEY: meta.to_json(), FORMAT_KEY: FORMAT})
        return Path(out.storage.data_path).parent


def _open_minari(source: str | Path, minari_root: str | Path | None = None):
    """A MinariDataset from a directory (the dataset's or its data/) or a Minari id."""
    minari = _minari()
    from minari.dataset.minari_dataset import MinariDataset

    p = Path(source).expanduser()
    for data in (p / "data", p):
        if (data / "metadata.json").is_file():
            return MinariDataset(data)
    with _datasets_root(minari_root):
        local = minari.list_local_datasets()
        if str(source) not in local:
            raise FileNotFoundError(
                f"{source}: neither a Minari dataset directory nor a local Minari id "
                f"(local: {sorted(local)[:10]})"
            )
        return minari.load_dataset(str(source))


def read_meta(mds, label: str):
    """The DatasetMeta a pia export stored in the Minari metadata, checked for the store."""
    from pia.store import DatasetMeta

    md = mds.storage.metadata
    if META_KEY not in md:
        raise ValueError(
            f"{label}: Minari dataset without '{META_KEY}' metadata (not written by `data "
            "export --format minari`): its observation layout and action semantics are unknown"
        )
    return DatasetMeta.from_json(dict(md[META_KEY]))


def _check_episode(label: str, i: int, ep, meta) -> tuple[bool, bool]:
    """(terminated, truncated) of Minari episode i after checking shapes and flags."""
    steps = len(ep.rewards)
    want = {
        "observations": (steps + 1, meta.obs_dim),
        "actions": (steps, meta.act_dim),
        "terminations": (steps,),
        "truncations": (steps,),
    }
    for key, shape in want.items():
        if np.shape(getattr(ep, key)) != shape:
            raise ValueError(
                f"{label}: episode {i} {key} shape {np.shape(getattr(ep, key))}, expected {shape}"
            )
    for key in ("terminations", "truncations"):
        early = np.flatnonzero(np.asarray(getattr(ep, key))[:-1])
        if len(early):
            raise ValueError(
                f"{label}: episode {i} has {key} before its last step (step {int(early[0])}); "
                "store episodes end only at their last transition"
            )
    return bool(ep.terminations[-1]), bool(ep.truncations[-1])


def import_minari(
    source: str | Path, out: str | Path, minari_root: str | Path | None = None
) -> Path:
    """Write the Minari dataset `source` (directory or id) as a store dataset at `out`, after
    the checks of `buffer.datasets` (layout, action semantics, source id, episodes). The
    store appears at `out` only when complete (written beside it, then renamed)."""
    from pia.pipeline.buffer import check_external
    from pia.store import DatasetWriter

    out = Path(out).expanduser()
    if out.exists():
        raise ValueError(f"{out} exists; import into a new path")
    mds = _open_minari(source, minari_root)
    label = str(source)
    meta = read_meta(mds, label)
    check_external(Path(label), meta, mds.total_episodes)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        with DatasetWriter(tmp / "ds", meta, durable=False) as writer:
            for i, ep in enumerate(mds.iterate_episodes()):
                terminated, truncated = _check_episode(label, i, ep, meta)
                writer.add_episode(ep.observations, ep.actions, ep.rewards, terminated, truncated)
        (tmp / "ds").rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def open_external_dataset(path: str | Path, cache_dir: str | Path | None = None) -> Path:
    """The store dataset for an external dataset path, as `buffer.datasets` could take it: a
    store dataset is returned as is; a Minari dataset (directory or local id) is imported
    once into `cache_dir` (default $PIA_CACHE_DIR/minari, else ~/.cache/pia/minari) and the
    cached store returned while its meta and counts still match the Minari dataset."""
    from pia.store import Dataset
    from pia.store.schema import MANIFEST

    p = Path(path).expanduser()
    if (p / MANIFEST).is_file():
        return p
    mds = _open_minari(path)
    meta = read_meta(mds, str(path))
    base = Path(cache_dir or Path(os.environ.get(CACHE_ENV, "~/.cache/pia")) / "minari")
    store = base.expanduser() / mds.id.replace("/", "__")
    if (store / MANIFEST).is_file():
        ds = Dataset.open(store)
        counts = (ds.num_episodes, ds.num_transitions)
        if ds.meta == meta and counts == (mds.total_episodes, mds.total_steps):
            return store
        raise ValueError(
            f"{store}: cached import of {path} no longer matches it (meta or counts); "
            "delete the cache entry"
        )
    return import_minari(path, store)


def minari_summary(source: str | Path, minari_root: str | Path | None = None) -> dict[str, Any]:
    """Id, episodes, steps and the pia meta of a Minari dataset (for messages and tests)."""
    mds = _open_minari(source, minari_root)
    return {
        "id": mds.id,
        "episodes": mds.total_episodes,
        "steps": mds.total_steps,
        "meta": read_meta(mds, str(source)).to_json(),
    }
