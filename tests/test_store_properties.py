"""Property-based tests of the store (Hypothesis; profiles in conftest.py: few examples by
default, many under --slow).

A scenario is a random sequence of writer sessions (random chunk and checksum block sizes,
episode lengths, input dtypes), each possibly crashing at a random low-level call (a write
cut short, a truncate or rename done or not), and of damage to random files at random
offsets (truncate, extend, bit flip, delete), data files and manifest alike.

Invariant (what reference/store.md, "Integrity", guarantees): after every step, either
`Dataset.open(path, verify=True)` raises a DatasetError naming the dataset, or it returns
exactly the committed episodes, bit for bit; damage detected before a writer session is
still detected after it (no writer launders it); a refused writer changes nothing on disk.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_store_helpers import episode, meta  # noqa: E402

from pia.store import Dataset, DatasetWriter  # noqa: E402
from pia.store.schema import DatasetError  # noqa: E402

DTYPES = [np.float32, np.float64, np.float16, np.int16]
FILES = [
    "manifest.json",
    "obs.npy",
    "action.npy",
    "reward.npy",
    "episode_obs_start.npy",
    "episode_trans_start.npy",
    "episode_length.npy",
    "episode_terminated.npy",
    "episode_truncated.npy",
    "episode_return.npy",
    ".writer.lock",
]


class Crash(BaseException):
    """Stands for the process dying: not an Exception, so no `except Exception` eats it."""


class CrashAt:
    """Patch the writer's system calls; the k-th one is cut short and raises Crash."""

    NAMES = ("pwrite", "ftruncate", "fsync", "replace")

    def __init__(self, k: int | None, after: bool, fraction: float):
        self.k, self.after, self.fraction, self.calls = k, after, fraction, 0
        self.real = {n: getattr(os, n) for n in self.NAMES}

    def _wrap(self, name):
        real = self.real[name]

        def call(*args):
            self.calls += 1
            if self.calls != self.k:
                return real(*args)
            if name == "pwrite":  # part of the bytes reach the file
                fd, data, offset = args
                real(
                    fd, bytes(memoryview(data).cast("B")[: int(len(data) * self.fraction)]), offset
                )
            elif self.after:
                real(*args)
            raise Crash(f"{name} #{self.k}")

        return call

    def __enter__(self):
        for n in self.NAMES:
            setattr(os, n, self._wrap(n))
        return self

    def __exit__(self, *exc):
        for n, f in self.real.items():
            setattr(os, n, f)


def make_episode(number: int, length: int, dtype) -> tuple:
    obs, action, reward = episode(0, number, length, seed=5)
    if np.issubdtype(dtype, np.integer):
        obs, action, reward = (np.round(x * 100) for x in (obs, action, reward))
    return tuple(np.asarray(x, dtype) for x in (obs, action, reward))


def expect(ep: tuple) -> tuple:
    """What the store must give back: the writer's documented cast to float32."""
    return tuple(np.asarray(x).astype(np.float32) for x in ep)


def snapshot(path: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir()) if p.name != ".writer.lock"}


def check(path: Path, committed: list[tuple], damaged: bool) -> bool:
    """The invariant; returns whether damage is (now) detected."""
    try:
        ds = Dataset.open(path, verify=True)
    except DatasetError as err:
        assert str(path) in str(err), f"error does not name the dataset: {err}"
        event(f"open refused: {type(err).__name__}")
        return True
    assert not damaged, "damage detected earlier is no longer detected: it was laundered"
    assert ds.num_episodes == len(committed)
    for i, want in enumerate(committed):
        ep = ds.episode(i)
        for key, w in zip(("obs", "action", "reward"), want, strict=True):
            assert ep[key].tobytes() == w.tobytes(), f"episode {i} {key} changed"
    return False


session = st.fixed_dictionaries(
    {
        "lengths": st.lists(st.integers(1, 25), min_size=0, max_size=4),
        "dtypes": st.lists(st.sampled_from(DTYPES), min_size=4, max_size=4),
        "crash_at": st.none() | st.integers(1, 80),
        "after": st.booleans(),
        "fraction": st.floats(0.0, 1.0),
        "durable": st.sampled_from([False, False, False, True]),
    }
)
damage = st.fixed_dictionaries(
    {
        "file": st.sampled_from(FILES),
        "kind": st.sampled_from(["truncate", "extend", "flip", "flip", "flip", "delete"]),
        "where": st.floats(0.0, 1.0, exclude_max=True),
        "bit": st.integers(0, 7),
        "extra": st.binary(min_size=1, max_size=40),
    }
)


def apply_damage(path: Path, d: dict) -> None:
    file = path / d["file"]
    if not file.is_file():
        return
    size = file.stat().st_size
    if d["kind"] == "truncate":
        os.truncate(file, int(size * d["where"]))
    elif d["kind"] == "extend":
        with open(file, "ab") as f:
            f.write(d["extra"])
    elif d["kind"] == "delete":
        file.unlink()
    elif size:
        data = bytearray(file.read_bytes())
        data[int(size * d["where"])] ^= 1 << d["bit"]
        file.write_bytes(bytes(data))


def run_session(path, s, committed, number, chunks) -> tuple[list[tuple], int, bool]:
    """One writer session; returns (committed episodes, next episode number, refused)."""
    before = snapshot(path) if path.exists() else None
    w, pending = None, None
    crash = CrashAt(s["crash_at"], s["after"], s["fraction"])
    try:
        with crash:
            w = DatasetWriter(path, meta(), durable=s["durable"], **chunks)
            for length, dtype in zip(s["lengths"], s["dtypes"], strict=False):
                pending = make_episode(number, length, dtype)
                w.add_episode(*pending, terminated=length % 2 == 0, truncated=length % 2 == 1)
                committed, number, pending = [*committed, expect(pending)], number + 1, None
            w.close()
    except DatasetError as err:  # refused to open: names the dataset and changed nothing
        assert w is None, f"a valid append failed: {err}"
        assert str(path) in str(err)
        assert before is None or snapshot(path) == before
        event("writer refused")
        return committed, number, True
    except Crash:
        event("crash in " + ("open" if w is None else "append" if pending else "close"))
        if w is not None and w._files is not None:
            w._release()  # the process is gone: its fds close, nothing is trimmed
        if pending is not None and path.is_dir():
            try:
                n = Dataset.open(path).num_episodes
            except DatasetError:
                n = len(committed)
            if n == len(committed) + 1:  # the crash came after the manifest's replace
                committed, number = [*committed, expect(pending)], number + 1
    return committed, number, False


# Examples are cheap (~30-100 ms): at least 60 even in the default tier.
@settings(max_examples=max(60, settings.default.max_examples))
@given(
    chunk_t=st.integers(1, 40),
    chunk_e=st.integers(1, 5),
    block=st.sampled_from([1, 5, 64, 1000, 1 << 22]),
    steps=st.lists(st.one_of(session, damage), min_size=1, max_size=7),
)
def test_committed_episodes_survive_crashes_or_damage_is_named(
    tmp_path_factory, chunk_t, chunk_e, block, steps
):
    path = tmp_path_factory.mktemp("prop") / "d"
    chunks = dict(chunk_transitions=chunk_t, chunk_episodes=chunk_e, checksum_block_bytes=block)
    committed: list[tuple] = []
    number, damaged = 0, False
    for step in steps:
        had_episodes = bool(committed)
        if "kind" in step:
            if path.is_dir():
                apply_damage(path, step)
            damaged = False  # a second flip may undo the first: judge afresh
        else:
            committed, number, refused = run_session(path, step, committed, number, chunks)
            if refused:
                assert (
                    damaged
                    or not (path / "manifest.json").exists()
                    or check(path, committed, damaged)
                ), "the writer refused a dataset the reader accepts"
        # With nothing committed there is nothing to launder: a writer may recreate the files.
        damaged = damaged and had_episodes
        if (path / "manifest.json").is_file():
            damaged = check(path, committed, damaged)
        elif committed:
            damaged = True  # the manifest is gone: nothing can be read (opening says so)
            with pytest.raises(FileNotFoundError, match=str(path)):
                Dataset.open(path)


@settings(max_examples=max(25, settings.default.max_examples))
@given(
    lengths=st.lists(st.integers(1, 20), min_size=1, max_size=5),
    block=st.sampled_from([1, 7, 64, 1 << 22]),
    name=st.sampled_from(FILES[1:-1]),
    where=st.floats(0.0, 1.0, exclude_max=True),
    bit=st.integers(0, 7),
    more=st.lists(st.integers(1, 10), max_size=2),
)
def test_any_bit_flip_in_committed_bytes_stays_detected(
    tmp_path_factory, lengths, block, name, where, bit, more
):
    """The checksum guarantee, exactly: a flip of any bit of any committed data byte of any
    field is found by `verify` (by every open for the episode tables), and still after a
    writer appended (a writer that re-derived checksums from the files would launder it)."""
    path = tmp_path_factory.mktemp("flip") / "d"
    with DatasetWriter(path, meta(), durable=False, checksum_block_bytes=block) as w:
        for i, n in enumerate(lengths):
            w.add_episode(*episode(0, i, n, 1), terminated=False, truncated=True)
    file = path / name
    data = bytearray(file.read_bytes())
    offset = 128 + int((len(data) - 128) * where)  # after close: exactly the committed bytes
    data[offset] ^= 1 << bit
    file.write_bytes(bytes(data))
    for step in ["open", *(["append"] if more else [])]:
        if step == "append":
            try:
                with DatasetWriter(path, meta(), durable=False) as w:
                    for i, n in enumerate(more):
                        w.add_episode(*episode(1, i, n, 1), terminated=True, truncated=False)
            except DatasetError as err:
                assert name in str(err)
        with pytest.raises(DatasetError, match=name):
            Dataset.open(path, verify=True)
