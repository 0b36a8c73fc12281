"""Read-only, memory-mapped access to a dataset directory, and episode sub-sampling.

`Dataset.open` validates the manifest against every file (dtype, row shape, row count, file
size, episode boundaries) and maps the large fields (obs, action, reward) without reading
them; only the per-episode tables (a few int64 per episode) are loaded into RAM.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pia.store.schema import Counts, field_table, read_manifest, read_npy_header


@dataclass(frozen=True)
class EpisodeTable:
    """Per-episode boundaries of a dataset or of a view's selected episodes, all (E,)."""

    obs_start: np.ndarray
    """First row of the episode in `obs`."""
    trans_start: np.ndarray
    """First row of the episode in `action` / `reward`."""
    length: np.ndarray
    """Transitions T (the episode has T+1 observations)."""
    terminated: np.ndarray
    """bool: the last transition ends in a terminal state."""
    truncated: np.ndarray
    """bool: the episode was cut off (bootstraps)."""
    ret: np.ndarray
    """float64 undiscounted return."""

    def take(self, idx: np.ndarray) -> EpisodeTable:
        return EpisodeTable(*(getattr(self, n)[idx] for n in self.__dataclass_fields__))


def _physical_memory_bytes() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 0


def _load_field(path: Path, spec, rows: int, random_access: bool | None) -> np.ndarray:
    """The first `rows` rows of a field file, memory-mapped read-only (never read whole).

    `random_access` (None: when the file exceeds half the physical memory) advises the map
    MADV_RANDOM, switching read-ahead off. A store that fits the page cache warms up faster
    with read-ahead; one larger than RAM would read ~128 KiB per 4 KiB page that a sampler
    touches (reference/store.md, Benchmarks).
    """
    file = path / spec.file
    if not file.is_file():
        raise FileNotFoundError(f"{file}: missing (manifest lists field {spec.name!r})")
    dtype, shape, offset = read_npy_header(file)
    if dtype != np.dtype(spec.dtype) or tuple(shape[1:]) != spec.row_shape:
        raise ValueError(
            f"{file}: array is {dtype} with rows of {tuple(shape[1:])}, manifest "
            f"says {np.dtype(spec.dtype)} with rows of {spec.row_shape}"
        )
    if shape[0] < rows:
        raise ValueError(f"{file}: has {shape[0]} rows, manifest commits {rows} (truncated?)")
    need = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    size = os.path.getsize(file)
    if size < need:
        raise ValueError(f"{file}: truncated, {size} bytes on disk, header promises {need}")
    if rows == 0:
        return np.zeros((0, *spec.row_shape), dtype)
    with open(file, "rb") as f:
        mm = mmap.mmap(f.fileno(), need, access=mmap.ACCESS_READ)
    if random_access is None:
        random_access = need > _physical_memory_bytes() // 2
    if random_access and hasattr(mmap, "MADV_RANDOM"):
        mm.madvise(mmap.MADV_RANDOM)
    arr = np.ndarray((rows, *spec.row_shape), dtype, buffer=mm, offset=offset)
    arr.flags.writeable = False
    return arr


class Dataset:
    """A dataset opened read-only. `obs` (N+E, D), `action` (N, A), `reward` (N,) are
    memory-mapped; `episodes` is the EpisodeTable. refresh() picks up newly committed
    episodes of a dataset that is still being written (the online buffer)."""

    def __init__(self, path: Path, random_access: bool | None = None):
        self.path = Path(path)
        self.random_access = random_access
        self.refresh(force=True)

    @classmethod
    def open(cls, path: str | Path, random_access: bool | None = None) -> Dataset:
        """Open and validate. random_access: MADV_RANDOM on the maps (None: automatic, on
        for files larger than half the physical memory)."""
        return cls(Path(path), random_access)

    def refresh(self, force: bool = False) -> bool:
        """Re-read the manifest; if it committed more (or `force`), re-map and re-validate.
        Returns whether anything changed."""
        meta, counts, commit = read_manifest(self.path)
        if not force and commit == self.commit:
            return False
        if not force and meta != self.meta:
            raise ValueError(f"{self.path}: meta changed while open")
        arrays = {
            s.name: _load_field(self.path, s, counts.rows(s.axis), self.random_access)
            for s in field_table(meta)
        }
        table = EpisodeTable(
            *(
                np.array(arrays[f"episode_{n}"])
                for n in ("obs_start", "trans_start", "length", "terminated", "truncated", "return")
            )
        )
        _check_episodes(self.path, table, counts)
        self.meta, self.counts, self.commit = meta, counts, commit
        self.obs, self.action, self.reward = arrays["obs"], arrays["action"], arrays["reward"]
        self.episodes = table
        return True

    @property
    def num_episodes(self) -> int:
        return self.counts.episodes

    @property
    def num_transitions(self) -> int:
        return self.counts.transitions

    def episode(self, i: int) -> dict[str, np.ndarray | bool]:
        """Episode i as read-only views: obs (T+1, D), action (T, A), reward (T,), flags."""
        return _episode(self, self.episodes, i)

    def returns(self) -> np.ndarray:
        """(E,) float64 undiscounted return of each episode."""
        return self.episodes.ret.copy()

    @property
    def label(self) -> str:
        return str(self.path)

    def __repr__(self) -> str:
        m = self.meta
        return (
            f"Dataset({self.path}, {self.num_episodes} episodes, {self.num_transitions} "
            f"transitions, track={m.track_id}, source={m.source_id})"
        )


class DatasetView:
    """A fixed subset of a Dataset's episodes (no data copied); samplers accept it wherever
    they accept a Dataset."""

    def __init__(self, base: Dataset, episode_idx: np.ndarray, note: str):
        self.base = base
        self.episode_idx = np.asarray(episode_idx, np.int64)  # (E',) sorted
        self.note = note
        self._table = base.episodes.take(self.episode_idx)  # episodes only ever get appended

    meta = property(lambda self: self.base.meta)
    obs = property(lambda self: self.base.obs)
    action = property(lambda self: self.base.action)
    reward = property(lambda self: self.base.reward)
    episodes = property(lambda self: self._table)
    num_episodes = property(lambda self: len(self.episode_idx))
    num_transitions = property(lambda self: int(self.episodes.length.sum()))
    label = property(lambda self: f"{self.base.path} [{self.note}]")

    def refresh(self) -> bool:
        """The selection is fixed; refreshing the base only re-maps it."""
        return self.base.refresh()

    def episode(self, i: int) -> dict[str, np.ndarray | bool]:
        return _episode(self, self.episodes, i)

    def returns(self) -> np.ndarray:
        return self.episodes.ret.copy()


def _episode(ds, table: EpisodeTable, i: int) -> dict[str, np.ndarray | bool]:
    if not -len(table.length) <= i < len(table.length):
        raise IndexError(f"episode {i} out of range ({len(table.length)} episodes)")
    o, t, n = int(table.obs_start[i]), int(table.trans_start[i]), int(table.length[i])
    return {
        "obs": ds.obs[o : o + n + 1],
        "action": ds.action[t : t + n],
        "reward": ds.reward[t : t + n],
        "terminated": bool(table.terminated[i]),
        "truncated": bool(table.truncated[i]),
    }


def _check_episodes(path: Path, table: EpisodeTable, counts: Counts) -> None:
    """Episode boundaries must tile the obs and transition rows exactly."""
    n = table.length
    if (n < 1).any():
        raise ValueError(
            f"{path}: episode {int(np.argmax(n < 1))} has length {int(n[np.argmax(n < 1)])} < 1"
        )
    trans = np.concatenate([[0], np.cumsum(n)[:-1]]) if len(n) else n
    for name, got, want in (
        ("episode_trans_start", table.trans_start, trans),
        ("episode_obs_start", table.obs_start, trans + np.arange(len(n))),
    ):
        bad = np.flatnonzero(got != want)
        if len(bad):
            raise ValueError(
                f"{path}: {name}[{bad[0]}] = {got[bad[0]]}, boundaries imply "
                f"{want[bad[0]]} ({len(bad)} episodes inconsistent)"
            )
    if int(n.sum()) != counts.transitions:
        raise ValueError(
            f"{path}: episode lengths sum to {int(n.sum())}, manifest commits "
            f"{counts.transitions} transitions"
        )


def subsample(dataset: Dataset | DatasetView, fraction: float, seed: int) -> DatasetView:
    """A seeded fraction of whole episodes (App. F.7: 25/50/75/100 %), as a view.

    One permutation per seed, of which the first round(fraction * E) episodes are kept, so with
    one seed the 25 % view is inside the 50 % view, and so on.
    """
    if not 0.0 < fraction <= 1.0 or not np.isfinite(fraction):
        raise ValueError(f"fraction must be in (0, 1], got {fraction} (drop the dataset for 0)")
    num = dataset.num_episodes
    keep = round(fraction * num)
    if keep == 0:
        raise ValueError(f"fraction {fraction} of {num} episodes keeps none")
    order = np.random.default_rng(seed).permutation(num)[:keep]
    local = np.sort(order)
    if isinstance(dataset, DatasetView):
        return DatasetView(
            dataset.base, dataset.episode_idx[local], f"{dataset.note}, {fraction:g} seed {seed}"
        )
    return DatasetView(dataset, local, f"{fraction:g} of episodes, seed {seed}")
