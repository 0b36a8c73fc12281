"""Shared by the agents' update-noise tests: one update step of two agent states compared."""

from __future__ import annotations

import jax
import numpy as np


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def assert_same_step(a, b, ma: dict, mb: dict, step: int) -> None:
    """States `a`, `b` after update step `step`: every leaf of the same dtype and within
    1e-6, every metric of `ma` within 1e-5 of `mb`'s."""
    for i, (u, v) in enumerate(zip(leaves(a), leaves(b), strict=True)):
        assert u.dtype == v.dtype, f"step {step}, state leaf {i}"
        worst = float(np.max(np.abs(u.astype(np.float64) - v), initial=0.0))
        assert worst <= 1e-6, f"step {step}, state leaf {i}: |diff| {worst:.3g} > 1e-6"
    for k in ma:
        assert abs(float(ma[k]) - float(mb[k])) <= 1e-5, f"step {step}: {k}"
