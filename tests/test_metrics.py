"""Appendix E metrics from episode infos."""

from __future__ import annotations

import math

import pytest

from pia.env.metrics import M_PER_MILE, episode_metrics


def ep(reason="", laps=(), dist=1000.0, ret=10.0):
    return {"reason": reason, "lap_times_s": list(laps), "distance_m": dist, "episode_return": ret}


def test_metrics_over_a_run():
    infos = [
        ep("crash", (), 300.0, 1.5),
        ep("low_speed", (), 50.0, 0.2),
        ep("crash", (95.0,), 5000.0, 40.0),
        ep("time_limit", (93.5, 92.0, float("nan")), 20000.0, 150.0),
    ]
    m = episode_metrics(infos)
    assert m["best_lap_s"] == 92.0
    assert m["best_reward"] == 150.0
    assert m["episodes_to_first_success"] == 2  # two failed episodes before
    assert (m["crashes"], m["low_speed"], m["failures"]) == (2, 1, 3)
    assert m["total_miles"] == pytest.approx(25350.0 / M_PER_MILE)
    assert m["miles_per_failure"] == pytest.approx(25350.0 / M_PER_MILE / 3)
    assert m["laps"] == 3 and m["episodes"] == 4


def test_first_episode_success_counts_zero():
    assert episode_metrics([ep("time_limit", (60.0,))])["episodes_to_first_success"] == 0


def test_no_failure_and_no_success():
    m = episode_metrics([ep("time_limit", (), 1609.344, 3.0)])
    assert m["failures"] == 0 and m["miles_per_failure"] == pytest.approx(1.0)  # lower bound
    assert math.isnan(m["best_lap_s"]) and math.isnan(m["episodes_to_first_success"])


def test_bad_infos_are_rejected():
    with pytest.raises(ValueError, match="unknown reason"):
        episode_metrics([ep("exploded")])
    with pytest.raises(ValueError, match="distance_m"):
        episode_metrics([ep(dist=float("inf"))])
    with pytest.raises(ValueError, match="lap times"):
        episode_metrics([ep(laps=(-3.0,))])
