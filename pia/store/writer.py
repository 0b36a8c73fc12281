"""Append-only, crash-safe writer of a dataset directory (reference/store.md).

Each field is one `.npy` file with capacity for more rows than are committed. Growth is by
whole chunks: the file is extended (sparse) first, then its fixed-size header is rewritten in
place with the new row count, so the file is a valid `.npy` at every moment. A commit
(one episode) writes the rows past the committed ones, fsyncs every data file, then atomically
replaces the manifest, whose counts and block checksums are what readers trust. A crash at any
moment therefore leaves the previous manifest or the new one, and every committed row intact.

Opening for append runs the readers' validation (`dataset.inspect`) before touching anything,
so a damaged dataset is refused, never "repaired"; the rules are in reference/store.md,
"Opening for append".
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from pia.store.dataset import inspect
from pia.store.integrity import extend_blocks, file_blocks
from pia.store.manifest import (
    CHECKSUM_BLOCK_BYTES,
    Checksums,
    fsync_dir,
    read_manifest_full,
    write_manifest,
)
from pia.store.schema import (
    LOCK,
    MANIFEST,
    NPY_HEADER_BYTES,
    Counts,
    DatasetError,
    DatasetMeta,
    FieldSpec,
    check_episode_param,
    field_table,
    first_meta_difference,
    is_int,
    npy_header,
    row_bytes,
)


class _GrowingNpy:
    """One field file opened for appending; rows beyond the manifest's count are scratch."""

    def __init__(self, path: Path, spec: FieldSpec, chunk_rows: int, capacity: int | None):
        """capacity: rows of the existing file usable as they are (`FieldFile.capacity`);
        None creates the file afresh (only when none of it is committed)."""
        self.file = path / spec.file
        self.spec = spec
        self.chunk_rows = chunk_rows
        self.dtype = np.dtype(spec.dtype)
        self.row_bytes = row_bytes(spec)
        self.fd = os.open(self.file, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            if capacity is None:
                os.ftruncate(self.fd, 0)
            self.capacity = capacity or 0
            self._resize(max(self.capacity, chunk_rows))
        except BaseException:
            os.close(self.fd)
            raise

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
        view = memoryview(rows).cast("B")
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


def _as_rows(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """`value` as float32 rows of `shape`. Allowed inputs: bool, integer and real floating
    arrays of any width, rounded to the nearest float32; refused (ValueError naming `name`):
    complex, strings, objects, other shapes, NaN/inf, and finite values beyond the float32
    range (they would become inf)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise DatasetError(
            f"{name}: dtype {arr.dtype} refused (bool, integer or real float only; complex "
            f"would lose its imaginary part)"
        )
    if arr.shape != shape:
        raise DatasetError(f"{name}: shape {arr.shape}, expected {shape}")
    with np.errstate(over="ignore"):  # overflow is reported below, naming the value
        out = np.array(arr, dtype=np.float32, order="C")
    bad = ~np.isfinite(out)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        if np.isfinite(arr[first]):
            raise DatasetError(
                f"{name}: value {arr[first]!r} at index {first} overflows float32 "
                f"({int(bad.sum())} such values)"
            )
        raise DatasetError(f"{name}: {int(bad.sum())} non-finite values, first at index {first}")
    return out


def _is_scratch(name: str) -> bool:
    """A temp manifest a crash mid-commit left behind: never committed, safe to delete."""
    return name.startswith(".manifest.") and name.endswith(".tmp")


class DatasetWriter:
    """Appends episodes to the dataset directory `path` (created if absent; appended to if it
    holds a dataset whose meta equals `meta`, else ValueError naming the first field that
    differs). One writer per dataset (an advisory lock is held until close()).

    Whole episodes: add_episode(). Live (online buffer): start_episode(obs0),
    add_step(action, reward, next_obs) ..., end_episode(terminated, truncated). Only ended
    episodes are committed and visible to readers; an open episode is dropped by close().
    `checksum_block_bytes` only applies when the dataset is created (then it is stored).
    """

    def __init__(
        self,
        path: str | Path,
        meta: DatasetMeta,
        chunk_transitions: int = 65536,
        chunk_episodes: int = 1024,
        durable: bool = True,
        checksum_block_bytes: int = CHECKSUM_BLOCK_BYTES,
    ):
        if not isinstance(meta, DatasetMeta):
            raise TypeError(f"DatasetWriter: meta must be a DatasetMeta, got {meta!r:.80}")
        for name, value in (
            ("chunk_transitions", chunk_transitions),
            ("chunk_episodes", chunk_episodes),
            ("checksum_block_bytes", checksum_block_bytes),
        ):
            if not is_int(value) or value < 1:
                raise ValueError(f"DatasetWriter: {name} must be an int >= 1, got {value!r}")
        if not meta.code_version:
            import pia

            meta = dataclasses.replace(meta, code_version=pia.__version__)
        self.path = Path(path)
        self.meta = meta
        self.durable = durable
        self._block_bytes = int(checksum_block_bytes)
        self._chunk = {
            "obs": chunk_transitions + chunk_episodes,
            "transition": chunk_transitions,
            "episode": chunk_episodes,
        }
        self._check_sizes()
        if self.path.exists() and not self.path.is_dir():
            raise DatasetError(f"{self.path}: exists and is not a directory")
        if self.path.is_dir() and not (self.path / MANIFEST).exists():
            self._check_fresh_dir()  # before creating even the lock file
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            self._lock_fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise DatasetError(f"{self.path / LOCK}: cannot open ({err.strerror})") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            raise RuntimeError(f"{self.path}: another DatasetWriter has it open") from None
        self._files: dict[str, _GrowingNpy] = {}
        self._pending: dict[str, list] | None = None
        try:
            if (self.path / MANIFEST).exists():
                self._resume()
            else:
                self._create()
        except BaseException:
            self._release()
            raise

    def _check_sizes(self) -> None:
        """Refuse layouts whose files could not be written (before anything is created)."""
        for spec in field_table(self.meta):
            if self._chunk[spec.axis] * row_bytes(spec) > 2**50:
                raise DatasetError(
                    f"DatasetWriter: a chunk of {spec.file} would take "
                    f"{self._chunk[spec.axis]} x {row_bytes(spec)} B > 1 PiB; lower the chunks"
                )
            try:
                npy_header(spec.dtype, (2**53, *spec.row_shape))
            except ValueError:
                raise DatasetError(
                    f"DatasetWriter: rows of {spec.row_shape} do not fit the store's "
                    f"{NPY_HEADER_BYTES}-byte .npy header (obs_dim / act_dim too large)"
                ) from None

    def _check_fresh_dir(self) -> None:
        """A directory without a manifest may hold only what a never-committed writer leaves
        (the lock, temp manifests). Field files there belong to a dataset that lost its
        manifest, or to a creation that crashed before our manifest-first order existed:
        nothing says which rows are committed, and creating would truncate them."""
        names = {p.name for p in self.path.iterdir()}
        layout = sorted(names & {s.file for s in field_table(self.meta)})
        if layout:
            raise DatasetError(
                f"{self.path}: holds field files {layout} but no {MANIFEST}, so nothing says "
                f"which of their rows are committed; refusing to write there (it would "
                f"truncate them). Restore {MANIFEST} from a copy, or, to start a new dataset "
                f"there on purpose, delete those files first"
            )
        strangers = sorted(n for n in names if n != LOCK and not _is_scratch(n))
        if strangers:
            raise DatasetError(
                f"{self.path}: has no {MANIFEST} but holds other files "
                f"{strangers[:5]}; refusing to write a dataset there"
            )

    def _remove_scratch(self) -> None:
        for p in self.path.iterdir():
            if _is_scratch(p.name):
                p.unlink(missing_ok=True)

    def _create(self) -> None:
        """Manifest first (nothing committed), then the files: a crash in between leaves a
        dataset that commits no rows, which the next writer recreates; never field files
        without a manifest."""
        self._check_fresh_dir()  # again, now under the lock
        self._remove_scratch()
        self.counts, self.commit = Counts(0, 0), 0
        self._blocks = {s.name: () for s in field_table(self.meta)}
        try:
            self._commit(self.counts, self._blocks)
            self._make_files(capacities=None)
        except BaseException:  # leave the directory as we found it (the lock file aside)
            for f in self._files.values():
                f.close()
            self._files = {}
            for spec in field_table(self.meta):
                (self.path / spec.file).unlink(missing_ok=True)
            (self.path / MANIFEST).unlink(missing_ok=True)
            raise

    def _make_files(self, capacities: dict[str, int] | None) -> None:
        for spec in field_table(self.meta):
            cap = None if capacities is None else capacities[spec.name]
            self._files[spec.name] = _GrowingNpy(self.path, spec, self._chunk[spec.axis], cap)

    def _resume(self) -> None:
        m = read_manifest_full(self.path)
        name = first_meta_difference(m.meta, self.meta)
        if name is not None:
            raise DatasetError(
                f"{self.path}: cannot append, meta field {name} differs "
                f"(dataset: {getattr(m.meta, name)!r}, writer: {getattr(self.meta, name)!r})"
            )
        if m.checksums is not None:
            self._block_bytes = m.checksums.block_bytes
        if m.counts.episodes == 0:
            # Nothing is committed, so no file holds data to keep: recreate them all (this is
            # how a writer that crashed while creating the dataset is recovered).
            self.counts, self.commit = m.counts, m.commit
            self._blocks = {s.name: () for s in field_table(self.meta)}
            self._remove_scratch()
            self._make_files(capacities=None)
            return
        ins = inspect(self.path)  # the readers' validation: damage is refused, not repaired
        m = ins.manifest
        if m.checksums is None:  # written before checksums: take them from the files now
            blocks = {n: file_blocks(ff, self._block_bytes) for n, ff in ins.files.items()}
        else:
            blocks = dict(m.checksums.blocks)
        self.counts, self.commit, self._blocks = m.counts, m.commit, blocks
        self._remove_scratch()
        self._make_files({n: ff.capacity for n, ff in ins.files.items()})

    def _commit(self, counts: Counts, blocks: dict[str, tuple[int, ...]]) -> None:
        if self.durable:
            for f in self._files.values():
                f.sync()
            fsync_dir(self.path)
        commit = self.commit + 1
        checksums = Checksums(self._block_bytes, blocks)
        try:
            write_manifest(
                self.path, self.meta, counts, commit, durable=self.durable, checksums=checksums
            )
        except BaseException:
            # Failed after the replace (e.g. the directory fsync): the commit stands, and the
            # next append must not overwrite it.
            try:
                landed = read_manifest_full(self.path).commit == commit
            except (OSError, ValueError):
                landed = False
            if landed:
                self.counts, self.commit, self._blocks = counts, commit, blocks
            raise
        self.counts, self.commit, self._blocks = counts, commit, blocks

    # ---- whole episodes -------------------------------------------------------------------

    def add_episode(
        self,
        obs,
        action,
        reward,
        terminated: bool,
        truncated: bool,
        params: Mapping[str, float] | None = None,
    ) -> None:
        """Commit one episode: obs (T+1, D) with the final observation, action (T, A),
        reward (T,); T >= 1; `params` the episode's value of each of meta.episode_params
        (e.g. {"grip": 0.93}; none for a dataset that records none). Refused (ValueError,
        nothing written): wrong shapes, dtypes other than bool/int/real float, NaN/inf,
        values beyond float32, missing or unexpected params, a param not finite and > 0.
        If writing fails (disk full, ...) the dataset stays exactly as committed before:
        the manifest is only replaced after every row is written."""
        if self._files is None:
            raise RuntimeError("DatasetWriter is closed")
        num_steps = len(np.asarray(reward).reshape(-1)) if np.ndim(reward) == 1 else -1
        if num_steps < 1:
            raise DatasetError(f"reward: shape {np.shape(reward)}, expected (T,) with T >= 1")
        meta = self.meta
        obs = _as_rows("obs", obs, (num_steps + 1, meta.obs_dim))
        action = _as_rows("action", action, (num_steps, meta.act_dim))
        reward = _as_rows("reward", reward, (num_steps,))
        for name, flag in (("terminated", terminated), ("truncated", truncated)):
            if not isinstance(flag, bool | np.bool_):
                raise DatasetError(f"{name} must be a bool, got {flag!r}")
        given = dict(params or {})
        if set(given) != set(meta.episode_params):
            raise DatasetError(
                f"params: got {sorted(given)}, the dataset records {list(meta.episode_params)} "
                "per episode (meta.episode_params)"
            )
        c = self.counts
        rows = {
            "obs": obs,
            "action": action,
            "reward": reward,
            "episode_obs_start": [c.observations],
            "episode_trans_start": [c.transitions],
            "episode_length": [num_steps],
            "episode_terminated": [bool(terminated)],
            "episode_truncated": [bool(truncated)],
            "episode_return": [reward.sum(dtype=np.float64)],
        }
        for name, value in given.items():
            rows[f"episode_{name}"] = [check_episode_param(f"params[{name!r}]", value)]
        blocks = {}
        for spec in field_table(meta):
            data = np.ascontiguousarray(rows[spec.name], dtype=spec.dtype)
            row0 = c.rows(spec.axis)
            self._files[spec.name].write(row0, data)
            blocks[spec.name] = extend_blocks(
                self._blocks[spec.name], row0 * row_bytes(spec), data, self._block_bytes
            )
        self._commit(Counts(c.episodes + 1, c.transitions + num_steps), blocks)

    # ---- live episodes (online buffer) ----------------------------------------------------

    def start_episode(self, obs0) -> None:
        """Begin a live episode at observation obs0 (D,). Each step is checked as it comes
        (the rules of add_episode), so bad input fails at the step, not at the end."""
        if self._pending is not None:
            raise RuntimeError("start_episode: the previous episode was not ended")
        if np.shape(obs0) != (self.meta.obs_dim,):
            raise DatasetError(
                f"start_episode: obs0 shape {np.shape(obs0)}, expected ({self.meta.obs_dim},)"
            )
        obs0 = _as_rows("start_episode: obs0", obs0, (self.meta.obs_dim,))
        self._pending = {"obs": [obs0], "action": [], "reward": []}

    def add_step(self, action, reward, next_obs) -> None:
        """One transition of the live episode: action (A,), scalar reward, next_obs (D,)."""
        if self._pending is None:
            raise RuntimeError("add_step before start_episode")
        step = len(self._pending["action"])
        checked = []
        for name, value, shape in (
            ("action", action, (self.meta.act_dim,)),
            ("reward", reward, ()),
            ("next_obs", next_obs, (self.meta.obs_dim,)),
        ):
            if np.shape(value) != shape:
                raise DatasetError(
                    f"add_step {step}: {name} shape {np.shape(value)}, expected {shape}"
                )
            checked.append(_as_rows(f"add_step {step}: {name}", value, shape))
        for key, value in zip(("action", "reward", "obs"), checked, strict=True):
            self._pending[key].append(value)

    def end_episode(
        self, terminated: bool, truncated: bool, params: Mapping[str, float] | None = None
    ) -> None:
        """Commit the live episode (it must have at least one step; `params` as in
        add_episode)."""
        if self._pending is None:
            raise RuntimeError("end_episode before start_episode")
        if not self._pending["action"]:
            raise DatasetError("end_episode: the episode has no step (T >= 1 required)")
        p = self._pending
        self.add_episode(
            np.stack(p["obs"]), np.stack(p["action"]), np.stack(p["reward"]), terminated,
            truncated, params,
        )  # fmt: skip
        self._pending = None

    # ---- lifetime -------------------------------------------------------------------------

    def close(self) -> None:
        """Drop any open episode, shrink the files to the committed rows, release the lock."""
        if self._files is None:
            return
        self._pending = None
        try:
            for f in self._files.values():
                f.trim(self.counts.rows(f.spec.axis))
                f.sync()
        finally:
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
