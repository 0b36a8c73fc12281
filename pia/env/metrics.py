"""The evaluation metrics of Appendix E, from the final infos of a sequence of episodes.

One function, `episode_metrics`, used by every experiment. Episode infos are RacingEnv's
info dicts at the last step (or `pia.env.vector.episode_infos` rows), in episode order.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from pia.env.config import REASONS

M_PER_MILE = 1609.344


def _lap_times(info: Mapping, k: int) -> list[float]:
    times = [float(t) for t in info.get("lap_times_s", [])]
    times = [t for t in times if not math.isnan(t)]
    if any(not math.isfinite(t) or t <= 0.0 for t in times):
        raise ValueError(f"episode {k}: lap times must be finite and > 0, got {times}")
    return times


def episode_metrics(infos: Iterable[Mapping]) -> dict[str, float]:
    """Appendix E metrics.

    Returns a flat dict:
        best_lap_s: minimum completed lap time (NaN if no lap: the paper's "Fail").
        best_reward: maximum episodic return (`episode_return`).
        episodes_to_first_success: episodes before the first one with a completed (timed,
            hence valid) lap, i.e. its 0-based index (the paper's Table 7 reports 0.00 for
            runs that never failed); NaN if none.
        crashes: episodes ended with 3+ wheels out ('crash').
        low_speed: episodes ended by the low-speed rule ('low_speed').
        failures: crashes + low_speed.
        total_miles: distance driven over all episodes, miles.
        miles_per_failure: total_miles / max(failures, 1): with no failure it is the total
            distance, a lower bound (finite, so it can be averaged over seeds and stored in
            JSON).
        episodes, laps: counts.
    """
    rows = list(infos)
    best_lap = math.nan
    best_reward = math.nan
    first_success = math.nan
    crashes = low_speed = laps = 0
    distance_m = 0.0
    for k, info in enumerate(rows):
        reason = info.get("reason", "")
        if reason not in REASONS:
            raise ValueError(f"episode {k}: unknown reason {reason!r}; expected one of {REASONS}")
        dist = float(info.get("distance_m", 0.0))
        ret = float(info.get("episode_return", math.nan))
        if not math.isfinite(dist) or dist < 0.0:
            raise ValueError(f"episode {k}: distance_m must be finite and >= 0, got {dist}")
        if math.isinf(ret):
            raise ValueError(f"episode {k}: episode_return is infinite")
        times = _lap_times(info, k)
        crashes += reason == "crash"
        low_speed += reason == "low_speed"
        distance_m += dist
        laps += len(times)
        if times:
            best_lap = min(best_lap, *times) if not math.isnan(best_lap) else min(times)
            if math.isnan(first_success):
                first_success = float(k)
        if not math.isnan(ret):
            best_reward = ret if math.isnan(best_reward) else max(best_reward, ret)
    failures = crashes + low_speed
    total_miles = distance_m / M_PER_MILE
    return {
        "best_lap_s": best_lap,
        "best_reward": best_reward,
        "episodes_to_first_success": first_success,
        "crashes": float(crashes),
        "low_speed": float(low_speed),
        "failures": float(failures),
        "total_miles": total_miles,
        "miles_per_failure": total_miles / max(failures, 1),
        "episodes": float(len(rows)),
        "laps": float(laps),
    }
