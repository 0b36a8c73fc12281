"""Shared helpers of the store tests: synthetic episodes whose observations encode where
they come from (channel 0: dataset tag, 1: episode number, 2: step), so a test can check any
sample against the episode it must have come from."""

from __future__ import annotations

import numpy as np

from pia.store import DatasetMeta, DatasetWriter

OBS_DIM, ACT_DIM = 6, 3


def meta(track="SIL", source="ode", **kw) -> DatasetMeta:
    base = dict(
        obs_layout="test-6-v1",
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        action_semantics="test-delta-v1",
        track_id=track,
        source_id=source,
        dynamics="ode",
        dynamics_digest="abc",
        policy="random",
        seed=3,
    )
    return DatasetMeta(**{**base, **kw})


def episode(tag: int, number: int, length: int, seed: int):
    """obs (T+1, D), action (T, A), reward (T,): random, with provenance in obs[:, :3]."""
    rng = np.random.default_rng([seed, tag, number])
    obs = rng.normal(size=(length + 1, OBS_DIM)).astype(np.float32)
    obs[:, 0], obs[:, 1], obs[:, 2] = tag, number, np.arange(length + 1)
    action = rng.uniform(-1, 1, size=(length, ACT_DIM)).astype(np.float32)
    reward = rng.normal(size=length).astype(np.float32)
    return obs, action, reward


def write(path, lengths, tag=0, seed=0, terminated_every=3, chunk=16, durable=False, **meta_kw):
    """Write episodes of the given lengths; every `terminated_every`-th one terminates.
    durable=False by default: fsyncs on the shared CI disk dominate test time."""
    m = meta(**meta_kw)
    with DatasetWriter(path, m, chunk_transitions=chunk, chunk_episodes=4, durable=durable) as w:
        for i, n in enumerate(lengths):
            term = i % terminated_every == terminated_every - 1
            w.add_episode(*episode(tag, i, n, seed), terminated=term, truncated=not term)
    return path
