"""Means, IQM and stratified-bootstrap intervals (pia.experiments.stats), against exact
cases, scipy, and rliable when it is installed."""

import numpy as np
import pytest

from pia.experiments.stats import iqm, mean, point, stratified_bootstrap_ci, summarize


def test_iqm_is_scipys_trim_mean():
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for n in (1, 3, 4, 5, 8, 13):
        x = rng.normal(size=(7, n))
        np.testing.assert_allclose(iqm(x), scipy_stats.trim_mean(x, 0.25, axis=-1), rtol=1e-12)


def test_bootstrap_exact_cases():
    # two runs {0, 1}: the resampled mean is 0, 0.5 or 1 w.p. 1/4, 1/2, 1/4 -> [0, 1]
    assert stratified_bootstrap_ci(np.array([0.0, 1.0]), reps=4000) == (0.0, 1.0)
    assert stratified_bootstrap_ci(np.array([5.0])) == (5.0, 5.0)
    # stratified: one run per task is never resampled away -> a point
    lo, hi = stratified_bootstrap_ci(np.array([[1.0, 3.0]]))
    assert lo == hi == 2.0
    assert np.isnan(stratified_bootstrap_ci(np.array([np.nan, np.nan]))[0])


def test_interval_contains_mean_and_narrows_with_runs():
    rng = np.random.default_rng(0)
    few, many = rng.normal(10, 2, 3), rng.normal(10, 2, 300)
    for x in (few, many):
        lo, hi = stratified_bootstrap_ci(x)
        assert lo <= x.mean() <= hi and x.min() <= lo
    width = np.subtract(*stratified_bootstrap_ci(many)[::-1])
    assert width < 0.6  # ~ 2 * 1.96 * 2 / sqrt(300) = 0.45
    assert stratified_bootstrap_ci(few, seed=1) == stratified_bootstrap_ci(few, seed=1)


def test_failed_seeds_are_left_out_and_counted():
    s = summarize(np.array([100.0, np.nan, 110.0]))
    assert (s["n"], s["n_finite"], s["mean"]) == (3, 2, 105.0)
    assert "iqm" not in summarize(np.array([1.0, 2.0, 3.0]), with_iqm=True)
    cols = [np.array([1.0, 2.0, 3.0]), np.array([10.0, np.nan])]
    s = summarize(cols, with_iqm=True)
    assert s["n"] == 5 and s["n_finite"] == 4 and s["mean"] == pytest.approx(4.0)
    assert s["iqm"] == pytest.approx(2.5)  # middle two of (1, 2, 3, 10)
    assert point(cols, mean) == pytest.approx(4.0)


def test_matches_rliable():
    rly = pytest.importorskip("rliable.library")
    from rliable import metrics

    rng = np.random.default_rng(7)
    scores = rng.gamma(2.0, 1.0, size=(10, 4))  # (runs, tasks)
    assert point(scores, iqm) == pytest.approx(metrics.aggregate_iqm(scores), rel=1e-12)
    for ours, theirs in ((mean, metrics.aggregate_mean), (iqm, metrics.aggregate_iqm)):
        _, cis = rly.get_interval_estimates(
            {"m": scores}, lambda x, f=theirs: np.array([f(x)]), reps=20000
        )
        lo, hi = stratified_bootstrap_ci(scores, ours, reps=20000)
        ref_lo, ref_hi = cis["m"][:, 0]
        spread = ref_hi - ref_lo
        # two Monte Carlo estimates of the same percentiles: agree to ~1 % of the width
        assert abs(lo - ref_lo) < 0.03 * spread and abs(hi - ref_hi) < 0.03 * spread
