"""SAC+ODE phase 1 (Appendix F.8): gradient steps on a fixed dataset before online SAC.

The paper states only "50,000 steps gradient updates on ODE data"; we assume (baselines.md
section 2) uniform batches from the store's n-step `TransitionSampler` (same gamma and n as
online), the same losses and update order, alpha and target updates included. Phase 2 is the
ordinary online loop (`pia.sac.train.Trainer`) started from the returned state; the offline
data never enters the online replay buffer (F.8).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pia.sac import agent
from pia.sac.config import SACConfig

Sampler = Callable[[np.random.Generator, int], dict]
"""`sample(rng, batch_size) -> dict` with at least agent.BATCH_KEYS (TransitionSampler)."""


def pretrain_offline(
    state: agent.SACState,
    sample: Sampler,
    num_updates: int,
    cfg: SACConfig,
    rng: np.random.Generator,
    updates_per_call: int = 32,
    log: Callable[[dict], None] | None = None,
    log_every: int = 1000,
) -> agent.SACState:
    """`num_updates` SAC updates on batches drawn by `sample`; K per jitted call.

    The first batch is validated (fields, shapes, finiteness) so a dataset of another layout
    fails with a clear error instead of a shape error inside jit.
    """
    if num_updates < 0 or updates_per_call < 1:
        raise ValueError(
            f"need num_updates >= 0 and updates_per_call >= 1, got "
            f"{num_updates}, {updates_per_call}"
        )
    obs_dim = int(np.shape(state.policy_params[0]["w"])[0])
    act_dim = int(np.shape(state.policy_params[-1]["w"])[1]) // 2
    done, checked, next_log = 0, False, log_every
    while done < num_updates:
        k = min(updates_per_call, num_updates - done)
        batches = [sample(rng, cfg.batch_size) for _ in range(k)]
        if not checked:
            agent.validate_batch(batches[0], obs_dim, act_dim)
            checked = True
        stack = {n: np.stack([b[n] for b in batches]) for n in agent.BATCH_KEYS}  # (K, B, ...)
        state, metrics = agent.update_many(state, cfg, stack)
        done += k
        if log is not None and done >= next_log:
            log(
                {
                    "kind": "pretrain",
                    "update_step": done,
                    **{n: float(v) for n, v in metrics.items()},
                }
            )
            next_log += log_every
    return state
