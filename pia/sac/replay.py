"""The online replay buffer: a NumPy ring of assembled n-step transitions, sampled uniformly
with replacement (discor.pytorch). Saved and restored as plain arrays for exact resume."""

from __future__ import annotations

import numpy as np

from pia.sac.agent import BATCH_KEYS


class ReplayBuffer:
    """Fixed-capacity ring of (obs, action, reward, next_obs, discount), float32."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        shapes = {
            "obs": (obs_dim,),
            "action": (act_dim,),
            "reward": (),
            "next_obs": (obs_dim,),
            "discount": (),
        }
        self.data = {k: np.zeros((capacity, *shapes[k]), np.float32) for k in BATCH_KEYS}
        self.size = 0
        self.pos = 0

    def __len__(self) -> int:
        return self.size

    def add(self, batch: dict[str, np.ndarray]) -> None:
        """Append E transitions (each field (E, ...)); the oldest are overwritten when full."""
        e = len(batch["reward"])
        if e == 0:
            return
        for k in BATCH_KEYS:
            arr = np.asarray(batch[k], np.float32)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"replay: field {k!r} has non-finite values")
        idx = (self.pos + np.arange(e)) % self.capacity
        for k in BATCH_KEYS:
            self.data[k][idx] = batch[k]
        self.pos = int((self.pos + e) % self.capacity)
        self.size = int(min(self.size + e, self.capacity))

    def sample(self, rng: np.random.Generator, batch_size: int, num_batches: int = 1) -> dict:
        """Uniform with replacement; fields shaped (K, B, ...) for K = num_batches."""
        if self.size == 0:
            raise ValueError("replay: cannot sample from an empty buffer")
        idx = rng.integers(0, self.size, size=(num_batches, batch_size))
        return {k: self.data[k][idx] for k in BATCH_KEYS}

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The filled part and the ring position, for a checkpoint."""
        out = {k: v[: self.size] for k, v in self.data.items()}
        out["pos"] = np.asarray(self.pos, np.int32)
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Inverse of `state_arrays`; shapes are checked against this buffer."""
        size = len(arrays["reward"])
        if size > self.capacity:
            raise ValueError(f"replay: saved size {size} exceeds capacity {self.capacity}")
        for k in BATCH_KEYS:
            arr = np.asarray(arrays[k])
            if arr.shape[1:] != self.data[k].shape[1:] or len(arr) != size:
                raise ValueError(f"replay: saved field {k!r} has shape {arr.shape}")
            self.data[k][:size] = arr
        self.size, self.pos = size, int(arrays["pos"])
