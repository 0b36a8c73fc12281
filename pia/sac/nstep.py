"""n-step return assembly over N environments stepped in lock-step (host side, NumPy).

Each env keeps a window of its last n (s, a, r). After every step, an env whose window is
full emits its oldest entry; an env whose episode ended (terminated or truncated) flushes
its whole window. Entry k emits (s_k, a_k, R_k, s_{k+m}, discount_k) with

    R_k = sum_{j<m} gamma^j r_{k+j},   discount_k = g(m) * (1 - terminated),

m <= n the rewards available. g(m) = gamma^m ("exact", our default) or gamma^n ("original",
discor.pytorch, which over-discounts the bootstrap of tails cut by a time limit; for true
terminals the factor is multiplied by 0 and the two agree). A termination wins over a
simultaneous truncation (gymnasium semantics; discor.pytorch would bootstrap it).
"""

from __future__ import annotations

import numpy as np


class NStepAssembler:
    """Vectorised n-step windows for N envs; `push` returns the transitions completed."""

    def __init__(
        self,
        num_envs: int,
        obs_dim: int,
        act_dim: int,
        n_step: int,
        gamma: float,
        tail_discount: str = "exact",
    ):
        if tail_discount not in ("exact", "original"):
            raise ValueError(f"tail_discount must be 'exact' or 'original', got {tail_discount!r}")
        if n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {n_step}")
        self.n, self.gamma, self.tail_discount = n_step, gamma, tail_discount
        self.obs = np.zeros((num_envs, n_step, obs_dim), np.float32)  # oldest first
        self.action = np.zeros((num_envs, n_step, act_dim), np.float32)
        self.reward = np.zeros((num_envs, n_step), np.float64)
        self.count = np.zeros(num_envs, np.int64)  # valid entries, right-aligned
        # powers[p, j] = gamma^(j - p) for j >= p: discounted suffix sums of the window.
        j = np.arange(n_step)
        self._powers = np.where(j[None] >= j[:, None], gamma ** (j[None] - j[:, None]), 0.0)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Drop the open windows (all envs, or where `mask` (N,) is True)."""
        self.count[slice(None) if mask is None else mask] = 0

    def push(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        active: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """Append one step for every env where `active` (N,) is True (default all).

        obs/next_obs (N, O), action (N, A), reward/terminated/truncated (N,); next_obs is the
        true final observation for envs whose episode ended. Returns a dict of (E, ...) arrays
        (obs, action, reward, next_obs, discount, env) for the E transitions completed.
        """
        n = self.n
        active = np.ones(len(self.count), bool) if active is None else np.asarray(active, bool)
        terminated = np.asarray(terminated, bool)
        done = active & (terminated | np.asarray(truncated, bool))
        # Shift the active windows left by one and write the new entry at the right end.
        for buf, new in ((self.obs, obs), (self.action, action), (self.reward, reward)):
            buf[active, :-1] = buf[active, 1:]
            buf[active, -1] = np.asarray(new)[active]
        self.count[active] = np.minimum(self.count[active] + 1, n)

        pos = np.arange(n)[None]  # (1, n)
        valid = pos >= (n - self.count)[:, None]  # (N, n)
        emit = np.zeros_like(valid)
        emit[done] = valid[done]  # flush whole window
        full = active & ~done & (self.count == n)
        emit[full, 0] = True  # oldest entry of a full window
        env_idx, p_idx = np.nonzero(emit)  # (E,), (E,)

        returns = self.reward @ self._powers.T  # (N, n): R at each window position
        m = n - p_idx  # rewards summed per emitted entry
        power = m if self.tail_discount == "exact" else np.full_like(m, n)
        discount = self.gamma**power * (1.0 - terminated[env_idx])
        out = {
            "obs": self.obs[env_idx, p_idx].copy(),
            "action": self.action[env_idx, p_idx].copy(),
            "reward": returns[env_idx, p_idx].astype(np.float32),
            "next_obs": np.asarray(next_obs, np.float32)[env_idx].copy(),
            "discount": discount.astype(np.float32),
            "env": env_idx,
        }
        self.count[done] = 0
        return out
