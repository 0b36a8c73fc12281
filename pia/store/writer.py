"""Append-only, crash-safe writer of a dataset directory (reference/store.md).

Each field is one `.npy` file with capacity for more rows than are committed. Growth is by
whole chunks: the file is extended (sparse) first, then its fixed-size header is rewritten in
place with the new row count, so the file is a valid `.npy` at every moment. A commit
(one episode) writes the rows past the committed ones, fsyncs every data file, then atomically
replaces the manifest, whose counts are what readers trust. A crash at any moment therefore
leaves the previous manifest or the new one, and every committed row intact.
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
from pathlib import Path

import numpy as np

from pia.store.schema import (
    LOCK,
    MANIFEST,
    NPY_HEADER_BYTES,
    Counts,
    DatasetMeta,
    FieldSpec,
    field_table,
    first_meta_difference,
    fsync_dir,
    npy_header,
    read_manifest,
    read_npy_header,
    write_manifest,
)


class _GrowingNpy:
    """One field file opened for appending; rows beyond the manifest's count are scratch."""

    def __init__(self, path: Path, spec: FieldSpec, chunk_rows: int, create: bool):
        self.file = path / spec.file
        self.spec = spec
        self.chunk_rows = chunk_rows
        self.dtype = np.dtype(spec.dtype)
        self.row_bytes = self.dtype.itemsize * int(np.prod(spec.row_shape, dtype=np.int64))
        self.fd = os.open(self.file, os.O_RDWR | os.O_CREAT, 0o644)
        if create:
            self.capacity = 0
            os.ftruncate(self.fd, 0)
            self._resize(chunk_rows)
            return
        dtype, shape, offset = read_npy_header(self.file)
        if dtype != self.dtype or tuple(shape[1:]) != spec.row_shape or offset != NPY_HEADER_BYTES:
            os.close(self.fd)
            raise ValueError(
                f"{self.file}: is {dtype}{shape} (header {offset} B), schema says "
                f"{self.dtype} rows of {spec.row_shape} (header {NPY_HEADER_BYTES} B)"
            )
        self.capacity = int(shape[0])
        self._resize(max(self.capacity, chunk_rows))

    def _resize(self, rows: int) -> None:
        # Extend first, then announce: the header never promises bytes the file lacks.
        size = NPY_HEADER_BYTES + rows * self.row_bytes
        if os.fstat(self.fd).st_size < size:
            os.ftruncate(self.fd, size)
        os.pwrite(self.fd, npy_header(self.spec.dtype, (rows, *self.spec.row_shape)), 0)
        self.capacity = rows

    def write(self, row0: int, rows: np.ndarray) -> None:
        end = row0 + len(rows)
        if end > self.capacity:
            self._resize(-(-end // self.chunk_rows) * self.chunk_rows)
        view = memoryview(np.ascontiguousarray(rows, dtype=self.dtype)).cast("B")
        offset = NPY_HEADER_BYTES + row0 * self.row_bytes
        while len(view):
            done = os.pwrite(self.fd, view, offset)
            view, offset = view[done:], offset + done

    def trim(self, rows: int) -> None:
        """Shrink to exactly `rows`: header first (so it never claims missing bytes), then
        truncate. The result is an ordinary `.npy` any reader can np.load."""
        os.pwrite(self.fd, npy_header(self.spec.dtype, (rows, *self.spec.row_shape)), 0)
        os.ftruncate(self.fd, NPY_HEADER_BYTES + rows * self.row_bytes)
        self.capacity = rows

    def sync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)


def _as_rows(name: str, value, dtype, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"{name}: shape {arr.shape}, expected {shape}")
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
        raise ValueError(f"{name}: dtype {arr.dtype} is not numeric")
    arr = arr.astype(dtype, copy=False)
    bad = ~np.isfinite(arr)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: {int(bad.sum())} non-finite values, first at index {first}")
    return arr


class DatasetWriter:
    """Appends episodes to the dataset directory `path` (created if absent; appended to if it
    holds a dataset whose meta equals `meta`, else ValueError naming the first field that
    differs). One writer per dataset (an advisory lock is held until close()).

    Whole episodes: add_episode(). Live (online buffer): start_episode(obs0),
    add_step(action, reward, next_obs) ..., end_episode(terminated, truncated). Only ended
    episodes are committed and visible to readers; an open episode is dropped by close().
    """

    def __init__(
        self,
        path: str | Path,
        meta: DatasetMeta,
        chunk_transitions: int = 65536,
        chunk_episodes: int = 1024,
        durable: bool = True,
    ):
        if chunk_transitions < 1 or chunk_episodes < 1:
            raise ValueError("chunk_transitions and chunk_episodes must be >= 1")
        if not meta.code_version:
            import pia

            meta = dataclasses.replace(meta, code_version=pia.__version__)
        self.path = Path(path)
        self.meta = meta
        self.durable = durable
        self.path.mkdir(parents=True, exist_ok=True)
        self._lock_fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            raise RuntimeError(f"{self.path}: another DatasetWriter has it open") from None
        self._files: dict[str, _GrowingNpy] = {}
        try:
            self._open_files(chunk_transitions, chunk_episodes)
        except BaseException:
            self._release()
            raise
        self._pending: dict[str, list] | None = None

    def _open_files(self, chunk_transitions: int, chunk_episodes: int) -> None:
        specs = field_table(self.meta)
        chunk = {
            "obs": chunk_transitions + chunk_episodes,
            "transition": chunk_transitions,
            "episode": chunk_episodes,
        }
        for stale in self.path.glob(".manifest.*.tmp"):  # left by a crash mid-commit
            stale.unlink()
        exists = (self.path / MANIFEST).is_file()
        if exists:
            old, self.counts, self.commit = read_manifest(self.path)
            name = first_meta_difference(old, self.meta)
            if name is not None:
                raise ValueError(
                    f"{self.path}: cannot append, meta field {name} differs "
                    f"(dataset: {getattr(old, name)!r}, "
                    f"writer: {getattr(self.meta, name)!r})"
                )
        else:
            ours = {s.file for s in specs} | {LOCK}
            strangers = sorted(p.name for p in self.path.iterdir() if p.name not in ours)
            if strangers:
                raise ValueError(
                    f"{self.path}: has no {MANIFEST} but holds other files "
                    f"{strangers[:5]}; refusing to write a dataset there"
                )
            self.counts, self.commit = Counts(0, 0), 0
        for spec in specs:
            self._files[spec.name] = _GrowingNpy(
                self.path, spec, chunk[spec.axis], create=not exists
            )
            if self._files[spec.name].capacity < self.counts.rows(spec.axis):
                raise ValueError(
                    f"{self._files[spec.name].file}: holds fewer rows than the "
                    f"manifest commits (truncated file)"
                )
        if not exists:
            self._commit(self.counts)

    def _commit(self, counts: Counts) -> None:
        if self.durable:
            for f in self._files.values():
                f.sync()
            fsync_dir(self.path)
        self.commit += 1
        write_manifest(self.path, self.meta, counts, self.commit, durable=self.durable)
        self.counts = counts

    # ---- whole episodes -------------------------------------------------------------------

    def add_episode(self, obs, action, reward, terminated: bool, truncated: bool) -> None:
        """Commit one episode: obs (T+1, D) with the final observation, action (T, A),
        reward (T,); T >= 1. Non-finite values or wrong shapes raise ValueError."""
        if self._files is None:
            raise RuntimeError("DatasetWriter is closed")
        num_steps = len(np.asarray(reward).reshape(-1)) if np.ndim(reward) == 1 else -1
        if num_steps < 1:
            raise ValueError(f"reward: shape {np.shape(reward)}, expected (T,) with T >= 1")
        meta = self.meta
        obs = _as_rows("obs", obs, np.float32, (num_steps + 1, meta.obs_dim))
        action = _as_rows("action", action, np.float32, (num_steps, meta.act_dim))
        reward = _as_rows("reward", reward, np.float32, (num_steps,))
        for name, flag in (("terminated", terminated), ("truncated", truncated)):
            if not isinstance(flag, bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {flag!r}")
        c, e = self.counts, self.counts.episodes
        f = self._files
        f["obs"].write(c.observations, obs)
        f["action"].write(c.transitions, action)
        f["reward"].write(c.transitions, reward)
        f["episode_obs_start"].write(e, np.array([c.observations], np.int64))
        f["episode_trans_start"].write(e, np.array([c.transitions], np.int64))
        f["episode_length"].write(e, np.array([num_steps], np.int64))
        f["episode_terminated"].write(e, np.array([bool(terminated)]))
        f["episode_truncated"].write(e, np.array([bool(truncated)]))
        f["episode_return"].write(e, np.array([reward.sum(dtype=np.float64)]))
        self._commit(Counts(e + 1, c.transitions + num_steps))

    # ---- live episodes (online buffer) ----------------------------------------------------

    def start_episode(self, obs0) -> None:
        if self._pending is not None:
            raise RuntimeError("start_episode: the previous episode was not ended")
        if np.shape(obs0) != (self.meta.obs_dim,):
            raise ValueError(
                f"start_episode: obs0 shape {np.shape(obs0)}, expected ({self.meta.obs_dim},)"
            )
        self._pending = {"obs": [np.array(obs0, np.float32)], "action": [], "reward": []}

    def add_step(self, action, reward, next_obs) -> None:
        if self._pending is None:
            raise RuntimeError("add_step before start_episode")
        step = len(self._pending["action"])
        for name, value, dim in (
            ("action", action, self.meta.act_dim),
            ("next_obs", next_obs, self.meta.obs_dim),
        ):
            if np.shape(value) != (dim,):
                raise ValueError(
                    f"add_step {step}: {name} shape {np.shape(value)}, expected ({dim},)"
                )
        self._pending["action"].append(np.array(action, np.float32))
        self._pending["reward"].append(np.float32(reward))
        self._pending["obs"].append(np.array(next_obs, np.float32))

    def end_episode(self, terminated: bool, truncated: bool) -> None:
        if self._pending is None:
            raise RuntimeError("end_episode before start_episode")
        p, self._pending = self._pending, None
        act_shape = (0, self.meta.act_dim)
        action = np.stack(p["action"]) if p["action"] else np.zeros(act_shape, np.float32)
        self.add_episode(
            np.stack(p["obs"]), action, np.array(p["reward"], np.float32), terminated, truncated
        )

    # ---- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Drop any open episode, shrink the files to the committed rows, release the lock."""
        if self._files is None:
            return
        self._pending = None
        for f in self._files.values():
            f.trim(self.counts.rows(f.spec.axis))
            f.sync()
        self._release()

    def _release(self) -> None:
        for f in (self._files or {}).values():
            f.close()
        self._files = None
        os.close(self._lock_fd)

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
