"""Read-only, memory-mapped access to a dataset directory, and episode sub-sampling.

`inspect` is the validation every open runs, by readers and writers alike: the manifest,
every field file against it (dtype, row shape, header, committed bytes present), the episode
tables against their checksums and against each other. `Dataset.open` then maps the large
fields (obs, action, reward) without reading them; only the per-episode tables (a few
numbers per episode) are loaded into RAM. `Dataset.verify` checks the large fields' bytes.
"""

from __future__ import annotations

import mmap
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pia.store.integrity import FieldFile, check_field, read_data, verify_blocks
from pia.store.manifest import Manifest, read_manifest_full
from pia.store.schema import (
    EPISODE_PARAMS,
    NPY_HEADER_BYTES,
    Counts,
    DatasetError,
    field_table,
)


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


# EpisodeTable attribute -> field of the episode axis.
_TABLE_FIELDS = {
    "obs_start": "episode_obs_start",
    "trans_start": "episode_trans_start",
    "length": "episode_length",
    "terminated": "episode_terminated",
    "truncated": "episode_truncated",
    "ret": "episode_return",
}


@dataclass(frozen=True)
class Inspection:
    """A dataset directory that passed `inspect`."""

    manifest: Manifest
    files: dict[str, FieldFile]
    episodes: EpisodeTable
    params: dict[str, np.ndarray]
    """meta.episode_params name -> its values (E,) float64."""


def inspect(path: Path) -> Inspection:
    """Validate the dataset at `path` without changing it; DatasetError (or
    DatasetFileMissing) naming the file and what is wrong. O(episodes): the large fields'
    bytes are not read (see `Dataset.verify`)."""
    path = Path(path)
    m = read_manifest_full(path)
    files = {s.name: check_field(path, s, m.counts.rows(s.axis)) for s in field_table(m.meta)}
    cols, raw = {}, {}
    for attr, name in _TABLE_FIELDS.items():
        ff = files[name]
        raw[name] = read_data(ff, 0, ff.data_bytes)
        if ff.spec.dtype == "|b1" and (np.frombuffer(raw[name], np.uint8) > 1).any():
            raise DatasetError(f"{ff.file}: holds bytes other than 0 and 1 (not booleans)")
        cols[attr] = np.frombuffer(raw[name], ff.spec.dtype).copy()
    table = EpisodeTable(**cols)
    params = {}
    for name in m.meta.episode_params:
        ff = files[f"episode_{name}"]
        raw[ff.spec.name] = read_data(ff, 0, ff.data_bytes)
        params[name] = np.frombuffer(raw[ff.spec.name], ff.spec.dtype).copy()

    def verify_tables() -> None:
        if m.checksums is not None:
            for name, data in raw.items():
                verify_blocks(files[name], m.checksums.blocks[name], m.checksums.block_bytes, data)

    try:
        _check_episodes(path, table, m.counts)
        _check_params(path, params)
    except DatasetError as bad:  # name the damaged file, and what its damage implies
        try:
            verify_tables()
        except DatasetError as crc:
            raise DatasetError(f"{crc}; so {bad}") from None
        raise
    verify_tables()
    return Inspection(m, files, table, params)


def _map(ff: FieldFile, random_access: bool | None) -> np.ndarray:
    """The committed rows of a field file, memory-mapped read-only (never read whole).

    `random_access` (None: when the file exceeds half the physical memory) advises the map
    MADV_RANDOM, switching read-ahead off. A store that fits the page cache warms up faster
    with read-ahead; one larger than RAM would read ~128 KiB per 4 KiB page that a sampler
    touches (reference/store.md, Benchmarks).
    """
    spec = ff.spec
    if ff.rows == 0:
        return np.zeros((0, *spec.row_shape), spec.dtype)
    need = NPY_HEADER_BYTES + ff.data_bytes
    try:
        with open(ff.file, "rb") as f:
            mm = mmap.mmap(f.fileno(), need, access=mmap.ACCESS_READ)
    except (OSError, ValueError) as err:
        raise DatasetError(f"{ff.file}: cannot map its committed bytes ({err})") from None
    if random_access is None:
        random_access = ff.size > _physical_memory_bytes() // 2
    if random_access and hasattr(mmap, "MADV_RANDOM"):
        mm.madvise(mmap.MADV_RANDOM)
    arr = np.ndarray((ff.rows, *spec.row_shape), spec.dtype, buffer=mm, offset=NPY_HEADER_BYTES)
    arr.flags.writeable = False
    return arr


class Dataset:
    """A dataset opened read-only. `obs` (N+E, D), `action` (N, A), `reward` (N,) are
    memory-mapped; `episodes` is the EpisodeTable. refresh() picks up newly committed
    episodes of a dataset that is still being written (the online buffer)."""

    def __init__(self, path: Path, random_access: bool | None = None):
        self.path = Path(path)
        self.random_access = random_access
        self.commit = None
        self.refresh(force=True)

    @classmethod
    def open(
        cls, path: str | Path, random_access: bool | None = None, verify: bool = False
    ) -> Dataset:
        """Open and validate (`inspect`). random_access: MADV_RANDOM on the maps (None:
        automatic, on for files larger than half the physical memory). verify: also check
        every byte of the large fields against the manifest's checksums (reads them all)."""
        ds = cls(Path(path), random_access)
        if verify:
            ds.verify()
        return ds

    def refresh(self, force: bool = False) -> bool:
        """Re-read the manifest; if it committed more (or `force`), re-map and re-validate.
        Returns whether anything changed. A dataset that did not just grow (fewer episodes,
        other meta, rewritten episodes) raises DatasetError: views and samplers built on it
        would silently point at other data."""
        if not force and read_manifest_full(self.path).commit == self.commit:
            return False
        ins = inspect(self.path)
        if not force:
            self._check_grew(ins)
        m = ins.manifest
        maps = {n: _map(ins.files[n], self.random_access) for n in ("obs", "action", "reward")}
        self.meta, self.counts, self.commit = m.meta, m.counts, m.commit
        self.checksums, self._files = m.checksums, ins.files
        self.obs, self.action, self.reward = maps["obs"], maps["action"], maps["reward"]
        self.episodes = ins.episodes
        self._params = ins.params
        return True

    def _check_grew(self, ins: Inspection) -> None:
        m, old = ins.manifest, self.episodes
        if m.meta != self.meta:
            raise DatasetError(f"{self.path}: meta changed while open")
        e = len(old.length)
        same = (
            m.counts.episodes >= e
            and all(
                np.array_equal(getattr(ins.episodes, a)[:e], getattr(old, a)) for a in _TABLE_FIELDS
            )
            and all(np.array_equal(ins.params[n][:e], v) for n, v in self._params.items())
        )
        if m.commit <= self.commit or not same:
            raise DatasetError(
                f"{self.path}: changed under a reader (commit {self.commit} -> {m.commit}, "
                f"episodes {e} -> {m.counts.episodes}, first {e} episodes "
                f"{'unchanged' if same else 'rewritten'}): it was replaced or rolled back, "
                f"not appended to; open it again"
            )

    def verify(self) -> bool:
        """Check every committed byte of obs, action and reward against the manifest's block
        crc32s (the episode tables are checked on every open). Reads the whole dataset.
        True when checked; False for a dataset written before checksums existed (nothing to
        compare with); DatasetError naming the file and block on a mismatch."""
        if self.checksums is None:
            return False
        cs = self.checksums
        for name in ("obs", "action", "reward"):
            verify_blocks(self._files[name], cs.blocks[name], cs.block_bytes)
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

    def episode_param(self, name: str) -> np.ndarray:
        """(E,) float64 value of the per-episode parameter `name` (schema.EPISODE_PARAMS,
        e.g. "grip": the grip scale each episode drove on); its nominal value (grip 1.0) for
        every episode of a dataset that does not record it (meta.episode_params)."""
        if name not in EPISODE_PARAMS:
            raise KeyError(f"episode parameter {name!r}: known are {sorted(EPISODE_PARAMS)}")
        if name in self._params:
            return self._params[name].copy()
        return np.full(self.num_episodes, EPISODE_PARAMS[name].nominal)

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

    def episode_param(self, name: str) -> np.ndarray:
        """(E',) values of the selected episodes (`Dataset.episode_param`)."""
        return self.base.episode_param(name)[self.episode_idx]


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
        i = int(np.argmax(n < 1))
        raise DatasetError(f"{path / 'episode_length.npy'}: episode {i} has length {n[i]} < 1")
    trans = np.concatenate([[0], np.cumsum(n)[:-1]]) if len(n) else n
    for name, got, want in (
        ("episode_trans_start", table.trans_start, trans),
        ("episode_obs_start", table.obs_start, trans + np.arange(len(n))),
    ):
        bad = np.flatnonzero(got != want)
        if len(bad):
            raise DatasetError(
                f"{path / (name + '.npy')}: {name}[{bad[0]}] = {got[bad[0]]}, boundaries imply "
                f"{want[bad[0]]} ({len(bad)} episodes inconsistent)"
            )
    if int(n.sum()) != counts.transitions:
        raise DatasetError(
            f"{path / 'episode_length.npy'}: episode lengths sum to {int(n.sum())}, manifest "
            f"commits {counts.transitions} transitions"
        )


def _check_params(path: Path, params: dict[str, np.ndarray]) -> None:
    """Per-episode parameters must be finite and > 0 (schema.EpisodeParam)."""
    for name, values in params.items():
        bad = np.flatnonzero(~(np.isfinite(values) & (values > 0.0)))
        if len(bad):
            first = float(values[bad[0]])
            raise DatasetError(
                f"{path / f'episode_{name}.npy'}: episode {bad[0]} has {name} {first!r}, "
                f"not finite and > 0 ({len(bad)} such episodes): the file is damaged; restore "
                "the dataset from a copy"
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
