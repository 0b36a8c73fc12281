"""S seeds of TD-MPC2 in one process (issue 18): agent states with a leading seed axis, updated
by `jax.vmap` of the single-seed update, so the seeds share one compilation and one dispatch.

There is no second update: `update_many` is `agent._update` under vmap, and each seed's state
is exactly `agent.init(key_s, ...)`, stacked. Per seed the result equals `agent.update` on the
same batches to float32 rounding (batched matmuls sum in another order; reference/tdmpc2.md,
"Seeds in one process", gives the measured tolerance); RNG keys and step counters are equal.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from pia.tdmpc2 import agent
from pia.tdmpc2.agent import TDMPC2State
from pia.tdmpc2.config import TDMPC2Config

TRACES = {"update_many": 0}
"""Times `update_many` was traced; tests check one compilation per (config, S)."""


def stack(states: Sequence[TDMPC2State]) -> TDMPC2State:
    """One state whose every array has a leading seed axis (S, ...), seeds in order."""
    if not states:
        raise ValueError("stack: no states (need at least one seed)")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)


def unstack(states: TDMPC2State, i: int) -> TDMPC2State:
    """Seed i's state (a copy: it outlives a later donation of `states`)."""
    S = num_seeds(states)
    if not -S <= i < S:
        raise IndexError(f"seed index {i} out of range for {S} seeds")
    return jax.tree_util.tree_map(lambda x: x[i], states)


def num_seeds(states: TDMPC2State) -> int:
    """S, the length of the leading seed axis; ValueError for a single-seed state."""
    if np.ndim(states.step) != 1:
        raise ValueError(
            f"not a seed-stacked state (step has shape {np.shape(states.step)}, expected "
            "(S,)): build it with seeds.init_many or seeds.stack"
        )
    return int(np.shape(states.step)[0])


def dims(states: TDMPC2State, cfg: TDMPC2Config) -> tuple[int, int]:
    """(obs_dim, act_dim) of one seed, from shapes only (no slicing)."""
    one = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), states)
    return agent.dims(one, cfg)


def init_many(keys, cfg: TDMPC2Config, obs_dim: int, act_dim: int) -> TDMPC2State:
    """`agent.init` of each key, stacked; keys: (S, 2) raw keys (PRNGKey(seed_s) per row)."""
    keys = jnp.asarray(keys)
    if keys.ndim != 2 or keys.shape[0] < 1 or keys.shape[1] != 2:
        raise ValueError(f"init_many: keys must be (S, 2) raw PRNG keys, got {keys.shape}")
    return stack([agent.init(k, cfg, obs_dim, act_dim) for k in keys])


def _update_many(states: TDMPC2State, cfg: TDMPC2Config, batches: dict) -> tuple[TDMPC2State, dict]:
    TRACES["update_many"] += 1
    return jax.vmap(agent._update, in_axes=(0, None, 0))(states, cfg, batches)


update_many_jit = jax.jit(_update_many, static_argnames="cfg", donate_argnames="states")


def stack_batches(batches: Sequence[dict], cfg: TDMPC2Config, obs_dim: int, act_dim: int) -> dict:
    """Each seed's batch checked as `agent.check_batch`, stacked to (S, B, ...)."""
    if not batches:
        raise ValueError("stack_batches: no batches (need one per seed)")
    checked = []
    for i, batch in enumerate(batches):
        try:
            checked.append(agent.check_batch(batch, cfg, obs_dim, act_dim))
        except ValueError as err:
            raise ValueError(f"batch of seed index {i}: {err}") from None
    shapes = [{k: v.shape for k, v in b.items()} for b in checked]
    for i, s in enumerate(shapes[1:], 1):
        if s != shapes[0]:
            raise ValueError(
                f"batch of seed index {i} has shapes {s}, seed index 0 {shapes[0]}: every seed "
                "needs a batch of the same size"
            )
    return {k: np.stack([b[k] for b in checked]) for k in checked[0]}


def update_many(
    states: TDMPC2State, cfg: TDMPC2Config, batches: Sequence[dict]
) -> tuple[TDMPC2State, dict]:
    """One gradient step of every seed, seed s on `batches[s]` (a batch as `agent.update`
    takes it). Returns the stacked states and the metrics, each (S,).

    The input states are donated (their buffers are reused): keep only the returned ones.
    """
    S = num_seeds(states)
    if len(batches) != S:
        raise ValueError(f"update_many: {len(batches)} batches for {S} seeds (one per seed)")
    obs_dim, act_dim = dims(states, cfg)
    return update_many_jit(states, cfg, stack_batches(batches, cfg, obs_dim, act_dim))
