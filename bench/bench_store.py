#!/usr/bin/env python3
"""Benchmark of the transition store (issue 6; figures go to reference/store.md).

1. Append rate: DatasetWriter (fsync per episode, and durable=False) vs copying into a
   preallocated in-RAM NumPy array, for a 5M-transition store (obs float32 (N, 125): 2.5 GB).
2. Sampling rate: batches/s of 1024 sequences of length 4 (SequenceSampler, horizon H = 3 of
   Table 18: 4 observations, 3 actions) from
   the memory-mapped store (page cache hot, and cold after posix_fadvise DONTNEED) vs the same
   sampler over in-RAM arrays and a bare NumPy gather; TransitionSampler (n=3) too.
3. A 50M-transition store (Table 18 capacity, 25.8 GB on disk if dense) opened and sampled:
   memory (RSS split into anonymous = real demand, and file-backed = reclaimable page cache).
   Its big fields are sparse files (zeros) so the bench needs no 25 GB of disk; manifest,
   headers and episode tables are real, so open/validate/index/sample run the real code.

Everything is written under a temp dir (default /tmp) and deleted afterwards.
Usage: python bench/bench_store.py [--transitions 5000000] [--episode-len 5000]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from pia.env.actions import ACT_DIM  # the racing env: [steer, throttle, brake]
from pia.env.observation import OBS_DIM  # its 125 ACGym channels
from pia.store import Dataset, DatasetMeta, DatasetWriter, SequenceSampler, TransitionSampler
from pia.store.schema import Counts, field_table, npy_header, write_manifest

HORIZON = 3  # Table 18: sequences of H + 1 = 4 observations


def _meta(track: str) -> DatasetMeta:
    return DatasetMeta(
        "acgym-125-v1",
        OBS_DIM,
        ACT_DIM,
        "acgym-delta-v1",
        track,
        "ode",
        dynamics="ode",
        policy="bench",
        seed=0,
    )


def _memory_mib() -> dict[str, float]:
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM", "RssAnon", "RssFile"):
            out[key] = int(value.split()[0]) / 1024
    return out


def _rate(fn, seconds: float) -> tuple[float, int]:
    fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0), n


def _episode_block(length: int):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(length + 1, OBS_DIM)).astype(np.float32)  # (T+1, 125)
    action = rng.uniform(-1, 1, size=(length, ACT_DIM)).astype(np.float32)
    reward = rng.normal(size=length).astype(np.float32)
    return obs, action, reward


def bench_append(root: Path, total: int, length: int, durable: bool) -> tuple[float, Path]:
    obs, action, reward = _episode_block(length)
    path = root / f"store_{'durable' if durable else 'fast'}"
    episodes = total // length
    t0 = time.perf_counter()
    with DatasetWriter(path, _meta("SIL"), chunk_transitions=1 << 18, durable=durable) as w:
        for i in range(episodes):
            w.add_episode(obs + np.float32(i), action, reward, i % 7 == 0, i % 7 != 0)
    return episodes * length / (time.perf_counter() - t0), path


def bench_append_ram(total: int, length: int):
    """Copy episodes into preallocated arrays: first pass (pages touched for the first time,
    like filling a fresh replay buffer), then a second pass over the same memory (steady
    state of a ring buffer)."""
    obs, action, reward = _episode_block(length)
    episodes = total // length
    ram_obs = np.empty((episodes * (length + 1), OBS_DIM), np.float32)
    ram_act = np.empty((episodes * length, ACT_DIM), np.float32)
    ram_rew = np.empty(episodes * length, np.float32)
    rates = []
    for _ in range(2):
        t0 = time.perf_counter()
        for i in range(episodes):
            o, t = i * (length + 1), i * length
            np.add(obs, np.float32(i), out=ram_obs[o : o + length + 1])
            ram_act[t : t + length] = action
            ram_rew[t : t + length] = reward
        rates.append(episodes * length / (time.perf_counter() - t0))
    return rates, (ram_obs, ram_act, ram_rew)


def _drop_page_cache(path: Path) -> None:
    """Evict the store's (clean, unmapped) pages so the next reads come from disk."""
    for name in ("obs", "action", "reward"):
        fd = os.open(path / f"{name}.npy", os.O_RDONLY)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        os.close(fd)


def _cold(path: Path, random_access: bool, n: int = 20) -> float:
    _drop_page_cache(path)  # the writer closed (and synced) the files: pages are clean
    seq = SequenceSampler(Dataset.open(path, random_access=random_access), horizon=HORIZON)
    rng = np.random.default_rng(3)
    t0 = time.perf_counter()
    for _ in range(n):
        seq.sample(rng, 1024)
    return n / (time.perf_counter() - t0)


def bench_sampling(path: Path, ram, seconds: float) -> dict[str, float]:
    out = {"seq_mmap_cold_random_advice": _cold(path, random_access=True)}
    _drop_page_cache(path)
    ds = Dataset.open(path)  # automatic advice: read-ahead on, the store fits in RAM
    seq = SequenceSampler(ds, horizon=HORIZON)
    rng = np.random.default_rng(1)
    t0, n = time.perf_counter(), 20
    for _ in range(n):
        seq.sample(rng, 1024)
    out["seq_mmap_cold_first20"] = n / (time.perf_counter() - t0)
    out["seq_mmap_warming"], _ = _rate(lambda: seq.sample(rng, 1024), seconds)
    ram_ds = Dataset.open(path)
    ram_ds.obs, ram_ds.action, ram_ds.reward = ram  # same bytes, in RAM
    seq_ram = SequenceSampler(ram_ds, horizon=HORIZON)
    starts = ram_ds.episodes.obs_start
    length = int(ram_ds.episodes.length[0])

    def bare():  # the floor: one fancy-index gather per field, no episode bookkeeping
        e = rng.integers(0, len(starts), 1024)
        t = rng.integers(0, length - HORIZON + 1, 1024)
        o = (starts[e] + t)[:, None] + np.arange(HORIZON + 1)
        a = (e * length + t)[:, None] + np.arange(HORIZON)
        return ram[0][o], ram[1][a], ram[2][a]

    tr = TransitionSampler(ds, n_step=3, gamma=0.992)
    contenders = {
        "seq_bare_numpy_ram": bare,
        "seq_ram": lambda: seq_ram.sample(rng, 1024),
        "seq_mmap_hot": lambda: seq.sample(rng, 1024),
        "transition_n3_mmap_hot": lambda: tr.sample(rng, 1024),
    }
    # Interleaved rounds, best of 3: the shared machine's load drifts within a run.
    for _ in range(3):
        for key, fn in contenders.items():
            out[key] = max(out.get(key, 0.0), _rate(fn, seconds / 3)[0])
    return out


def make_sparse_store(path: Path, total: int, length: int) -> None:
    """A store with real manifest, headers and episode tables, and sparse (zero) big fields."""
    meta = _meta("BIG")
    episodes = total // length
    counts = Counts(episodes, episodes * length)
    path.mkdir(parents=True)
    n = np.full(episodes, length, np.int64)
    trans = np.arange(episodes, dtype=np.int64) * length
    tables = {
        "episode_obs_start": trans + np.arange(episodes),
        "episode_trans_start": trans,
        "episode_length": n,
        "episode_terminated": np.zeros(episodes, bool),
        "episode_truncated": np.ones(episodes, bool),
        "episode_return": np.zeros(episodes),
    }
    for spec in field_table(meta):
        rows = counts.rows(spec.axis)
        with open(path / spec.file, "wb") as f:
            f.write(npy_header(spec.dtype, (rows, *spec.row_shape)))
            if spec.name in tables:
                f.write(tables[spec.name].astype(spec.dtype).tobytes())
            else:
                f.truncate(
                    f.tell() + rows * np.dtype(spec.dtype).itemsize * int(np.prod(spec.row_shape))
                )
    write_manifest(path, meta, counts, commit=1)


def bench_50m(root: Path, seconds: float) -> dict[str, float]:
    path = root / "store_50m"
    make_sparse_store(path, 50_000_000, 5000)
    before = _memory_mib()
    t0 = time.perf_counter()
    ds = Dataset.open(path)  # 25.8 GB > half the RAM: MADV_RANDOM chosen automatically
    seq = SequenceSampler(ds, horizon=HORIZON)
    t_open = time.perf_counter() - t0
    rng = np.random.default_rng(2)
    rate, n = _rate(lambda: seq.sample(rng, 1024), seconds)
    after = _memory_mib()
    apparent = sum(os.path.getsize(p) for p in path.iterdir())
    on_disk = sum(os.stat(p).st_blocks * 512 for p in path.iterdir())
    return {
        "transitions": ds.num_transitions,
        "apparent_GB": apparent / 1e9,
        "allocated_MB": on_disk / 1e6,
        "open_and_index_s": t_open,
        "batches": n,
        "batches_per_s": rate,
        "rss_before_MiB": before["VmRSS"],
        "rss_after_MiB": after["VmRSS"],
        "anon_after_MiB": after["RssAnon"],
        "file_after_MiB": after["RssFile"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=5_000_000)
    parser.add_argument("--episode-len", type=int, default=5000)
    parser.add_argument("--seconds", type=float, default=5.0, help="per sampling figure")
    parser.add_argument("--dir", default=tempfile.gettempdir())
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="pia_bench_store_", dir=args.dir))
    N, L = args.transitions, args.episode_len
    print(f"store bench: {N:,} transitions, episodes of {L}, obs float32 x{OBS_DIM}, in {root}")
    try:
        (rate_ram, rate_ram_touched), ram = bench_append_ram(N, L)
        rate_fast, path = bench_append(root, N, L, durable=False)
        gb = sum(os.path.getsize(p) for p in path.iterdir()) / 1e9
        # fsync per episode is bound by the disk; a fifth of the store shows its rate.
        n_durable = max(L, N // 5 // L * L)
        rate_durable, durable_path = bench_append(root, n_durable, L, durable=True)
        shutil.rmtree(durable_path)
        print(f"append  in-RAM numpy (first touch incl.) {rate_ram / 1e6:8.2f} M transitions/s")
        print(
            f"append  in-RAM numpy (memory touched)    {rate_ram_touched / 1e6:8.2f} M "
            f"transitions/s"
        )
        print(
            f"append  store durable=False              {rate_fast / 1e6:8.2f} M transitions/s "
            f"({rate_fast / rate_ram:.2f}x RAM)  store size {gb:.2f} GB"
        )
        print(
            f"append  store fsync per episode ({n_durable:,}) {rate_durable / 1e6:8.2f} M "
            f"transitions/s ({rate_durable / rate_ram:.2f}x RAM)"
        )
        s = bench_sampling(path, ram, args.seconds)
        ref = s["seq_ram"]
        print(f"sample  1024 sequences, H={HORIZON} (obs (1024, {HORIZON + 1}, 125)), batches/s:")
        for key, label in (
            ("seq_bare_numpy_ram", "bare numpy gather, RAM (best of 3)"),
            ("seq_ram", "SequenceSampler, RAM arrays (best of 3)"),
            ("seq_mmap_cold_random_advice", "SequenceSampler, mmap MADV_RANDOM, cold: 20"),
            ("seq_mmap_cold_first20", "SequenceSampler, mmap, cold: 20 batches"),
            ("seq_mmap_warming", "SequenceSampler, mmap, warming (after cold)"),
            ("seq_mmap_hot", "SequenceSampler, mmap, hot (best of 3)"),
            ("transition_n3_mmap_hot", "TransitionSampler n=3, mmap, hot (best of 3)"),
        ):
            print(f"  {label:46s} {s[key]:9.1f}  ({s[key] / ref:.2f}x sampler on RAM)")
        del ram
        b = bench_50m(root, args.seconds)
        print(
            f"50M store: {b['transitions']:,} transitions, {b['apparent_GB']:.1f} GB apparent "
            f"({b['allocated_MB']:.1f} MB allocated, sparse), open+index "
            f"{b['open_and_index_s'] * 1e3:.0f} ms, {b['batches_per_s']:.1f} batches/s"
        )
        print(
            f"  RSS before open {b['rss_before_MiB']:.0f} MiB, after {b['batches']} batches "
            f"{b['rss_after_MiB']:.0f} MiB (anonymous {b['anon_after_MiB']:.0f} MiB, "
            f"file-backed page cache {b['file_after_MiB']:.0f} MiB)"
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)
        print(f"removed {root}")


if __name__ == "__main__":
    main()
