"""Input checks the agents share at their public entry points (act, update): arrays of the
expected shape with only finite values, and integer ids within their one-hot range, each
with an error naming the argument instead of silent garbage inside a jitted call."""

from __future__ import annotations

import numpy as np


def finite(name: str, x, shape: tuple[int, ...]) -> np.ndarray:
    """`x` as float32 of exactly `shape`; ValueError naming `name`, the count and the first
    index of non-finite values otherwise."""
    x = np.asarray(x, dtype=np.float32)
    if x.shape != shape:
        raise ValueError(f"{name} has shape {x.shape}, expected {shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} has {int(bad.sum())} non-finite values (first at {first})")
    return x


def int_ids(name: str, ids, size: int, shape: tuple[int, ...]) -> np.ndarray:
    """`ids` as int32 of exactly `shape`, each in [0, size); ValueError naming `name`."""
    ids = np.asarray(ids)
    if ids.shape != shape or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(
            f"{name} must be an integer array of shape {shape}, got {ids.dtype}{ids.shape}"
        )
    if ids.size and (ids.min() < 0 or ids.max() >= size):
        raise ValueError(f"{name} out of range [0, {size}): min {ids.min()}, max {ids.max()}")
    return ids.astype(np.int32)


def initial_mean(cfg, num_envs: int, act_dim: int) -> np.ndarray:
    """(E, H, A) zeros, H = cfg.horizon: a planner's warm start before the first plan."""
    return np.zeros((num_envs, cfg.horizon, act_dim), np.float32)
