"""Aggregates over seeds with 95 % confidence intervals, as rliable computes them.

rliable (Agarwal et al., 2021, "Deep RL at the edge of the statistical precipice") reports
point estimates with stratified-bootstrap percentile intervals: each task's runs are
resampled with replacement independently of the other tasks, the aggregate is computed on
each resample, and the interval is the (2.5, 97.5) percentile of those aggregates
(`rliable.library.get_interval_estimates`, method 'percentile'). The IQM is the mean of the
middle 50 % of all runs (`rliable.metrics.aggregate_iqm`: scipy's trim_mean with 0.25).
Here in NumPy, so the default install needs neither; tests/test_experiment_stats.py checks
both against rliable when it is installed.

Failed values (NaN: no lap, hence no lap time) are left out of a task's runs; a task with
none left contributes nothing, and an aggregate with no value at all is NaN.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

Aggregate = Callable[[np.ndarray], np.ndarray]
"""Maps scores (B, N) to one aggregate per row (B,)."""


def mean(x: np.ndarray) -> np.ndarray:
    """Mean over the last axis: (..., N) -> (...)."""
    return np.mean(x, axis=-1)


def iqm(x: np.ndarray) -> np.ndarray:
    """Interquartile mean over the last axis: trim int(0.25 N) values at each end, then the
    mean (scipy.stats.trim_mean(x, 0.25, axis=-1), as rliable's aggregate_iqm)."""
    x = np.sort(x, axis=-1)
    n = x.shape[-1]
    cut = int(0.25 * n)
    return np.mean(x[..., cut : n - cut], axis=-1)


def _columns(scores: Sequence[np.ndarray] | np.ndarray) -> list[np.ndarray]:
    """Per task, its finite run scores: from a (runs, tasks) matrix or a list of vectors."""
    if isinstance(scores, np.ndarray):
        arr = np.asarray(scores, float)
        cols = [arr] if arr.ndim == 1 else [arr[:, t] for t in range(arr.shape[1])]
    else:
        cols = [np.asarray(c, float).ravel() for c in scores]
    return [c[np.isfinite(c)] for c in cols]


def point(scores, func: Aggregate = mean) -> float:
    """The aggregate of every finite score (NaN if none)."""
    flat = np.concatenate(_columns(scores) or [np.zeros(0)])
    return float(func(flat[None])[0]) if flat.size else float("nan")


def stratified_bootstrap_ci(
    scores,
    func: Aggregate = mean,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile interval of `func` over `reps` stratified bootstrap resamples.

    Args:
        scores: (runs,) for one task, (runs, tasks), or a list of per-task run vectors
            (tasks may have different run counts); NaN entries are left out.
        func: aggregate of a resample, (B, N) -> (B,): `mean`, `iqm`.
        reps: bootstrap resamples (rliable's default is 50,000; 2,000 give the 2.5 % and
            97.5 % points to about +-0.5 % of the spread).
        confidence: interval size (0.95: the 2.5 and 97.5 percentiles).
        seed: seed of the resampling (deterministic tables).
    Returns:
        (low, high); (v, v) when every task has one run; NaN when there is no score.
    """
    cols = [c for c in _columns(scores) if c.size]
    if not cols:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    samples = np.concatenate(
        [c[rng.integers(0, c.size, size=(reps, c.size))] for c in cols], axis=1
    )  # (reps, total runs)
    stats = func(samples)  # (reps,)
    tail = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(stats, [tail, 100.0 - tail])
    return float(lo), float(hi)


def summarize(values, reps: int = 2000, seed: int = 0, with_iqm: bool = False) -> dict:
    """{'n', 'n_finite', 'mean', 'ci_low', 'ci_high'} (+ 'iqm', 'iqm_low', 'iqm_high' when
    asked and at least 4 finite scores: below that the IQM trims nothing and is the mean)."""
    cols = _columns(values)
    n = np.size(values) if isinstance(values, np.ndarray) else sum(np.size(v) for v in values)
    finite = sum(c.size for c in cols)
    lo, hi = stratified_bootstrap_ci(cols, mean, reps=reps, seed=seed)
    out = {"n": int(n), "n_finite": int(finite), "mean": point(cols), "ci_low": lo,
           "ci_high": hi}  # fmt: skip
    if with_iqm and finite >= 4:
        lo, hi = stratified_bootstrap_ci(cols, iqm, reps=reps, seed=seed)
        out.update(iqm=point(cols, iqm), iqm_low=lo, iqm_high=hi)
    return out
