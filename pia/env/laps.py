"""Lap timing and termination counters as pure, batched functions (testable without a track).

Progress is the unwrapped centerline arclength `su` (m): it grows by the wrapped change of
`s` each step, so it counts laps and cannot be gamed by reversing over the line. A lap is
completed when `su` passes the next multiple of the track length; its time is interpolated
linearly inside the step at the crossing (ACGym takes AC's iLastTime, which AC times at the
line the same way).
"""

from __future__ import annotations

import numpy as np


def wrap_delta(ds_m: np.ndarray, length_m: float) -> np.ndarray:
    """Change of a cyclic arclength, wrapped into [-L/2, L/2) (N,)."""
    return (ds_m + 0.5 * length_m) % length_m - 0.5 * length_m


def lap_crossings(
    su_prev_m: np.ndarray,
    su_new_m: np.ndarray,
    next_line_m: np.ndarray,
    timing: np.ndarray,
    lap_start_s: np.ndarray,
    t_prev_s: np.ndarray,
    dt_s: float,
    length_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance the lap clocks of N cars over one step.

    Args:
        su_prev_m, su_new_m: (N,) unwrapped progress before and after the step.
        next_line_m: (N,) progress value of the next start-line crossing.
        timing: (N,) bool, whether a timed lap is running (False on the out-lap of a
            random start: the first crossing only starts the clock).
        lap_start_s: (N,) time the running lap started.
        t_prev_s: (N,) episode time at the start of the step.
        dt_s: step length. length_m: lap length.

    Returns:
        crossed (N,) bool, lap_time_s (N,) (NaN unless a timed lap was completed),
        next_line_m, timing, lap_start_s after the step.
    """
    crossed = su_new_m >= next_line_m
    dsu = np.where(crossed, su_new_m - su_prev_m, 1.0)
    frac = np.clip((next_line_m - su_prev_m) / dsu, 0.0, 1.0)
    t_cross = t_prev_s + frac * dt_s
    lap_time = np.where(crossed & timing, t_cross - lap_start_s, np.nan)
    next_line = np.where(crossed, next_line_m + length_m, next_line_m)
    new_timing = timing | crossed
    new_start = np.where(crossed, t_cross, lap_start_s)
    return crossed, lap_time, next_line, new_timing, new_start


def low_speed_counter(
    count: np.ndarray, armed: np.ndarray, speed_mps: np.ndarray, steps: np.ndarray,
    threshold_mps: float, grace_steps: int,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Consecutive steps below the threshold speed (N,) and the armed flag (N,).

    The clock is armed once the car reaches the threshold, or after `grace_steps` steps of
    the episode; it resets whenever the speed is at or above the threshold (ACGym).
    """
    fast = speed_mps >= threshold_mps
    armed = armed | fast | (steps > grace_steps)
    count = np.where(fast | ~armed, 0, count + 1)
    return count, armed
