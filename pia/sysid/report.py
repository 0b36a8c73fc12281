"""Open-loop replay of recorded telemetry through an ODE: the held-out error of a fit.

From measured states every `spacing_s` along each episode, the ODE (the NumPy spec,
pia.dynamics.ode.step, so the JAX transcription is not judged by itself) replays the
recorded controls for each horizon; the error is the distance between the replayed and the
measured position at the horizon, and the |speed| difference. Same statistics (median, p90)
as the open-loop table of reference/sim_gap.md.
"""

from __future__ import annotations

import numpy as np

from pia.dynamics import ode
from pia.dynamics.protocol import CONTROL_DT_S
from pia.params import CarParams
from pia.sysid.telemetry import Episode

HORIZONS_S = (1.0, 5.0, 25.0)
"""Open-loop horizons, s (as reference/sim_gap.py)."""


def replay_starts(episodes: list[Episode], horizon_steps: int, spacing_steps: int):
    """(episode index, start step) pairs whose horizon fits inside the episode."""
    return [
        (i, s)
        for i, e in enumerate(episodes)
        for s in range(0, e.controls.shape[0] - horizon_steps + 1, spacing_steps)
    ]


def replay_errors(
    episodes: list[Episode], car: CarParams, horizon_s: float, spacing_s: float = 2.0
) -> dict[str, np.ndarray]:
    """Per start: position error (m) and speed error (m/s) at horizon_s, batched over starts.
    Returns {"dpos_m": (K,), "dv_mps": (K,)} (empty arrays if no episode is long enough)."""
    H = int(round(horizon_s / CONTROL_DT_S))
    starts = replay_starts(episodes, H, int(round(spacing_s / CONTROL_DT_S)))
    if not starts:
        return {"dpos_m": np.zeros(0), "dv_mps": np.zeros(0)}
    x = np.stack([episodes[i].states[s] for i, s in starts])  # (K, 6)
    u = np.stack([episodes[i].controls[s : s + H] for i, s in starts], 1)  # (H, K, 4)
    g = np.array([episodes[i].grip[s] for i, s in starts])  # (K,)
    for t in range(H):
        x = ode.step(x, u[t], car, g)
    meas = np.stack([episodes[i].states[s + H] for i, s in starts])
    return {
        "dpos_m": np.hypot(x[:, 0] - meas[:, 0], x[:, 1] - meas[:, 1]),
        "dv_mps": np.abs(np.hypot(x[:, 3], x[:, 4]) - np.hypot(meas[:, 3], meas[:, 4])),
    }


def open_loop_table(episodes: list[Episode], cars: dict[str, CarParams]) -> list[dict]:
    """Rows {model, horizon_s, n, dpos_median_m, dpos_p90_m, dv_median_mps, dv_p90_mps}."""
    rows = []
    for name, car in cars.items():
        for h in HORIZONS_S:
            r = replay_errors(episodes, car, h)
            n = r["dpos_m"].size
            rows.append({
                "model": name, "horizon_s": h, "n": n,
                "dpos_median_m": _q(r["dpos_m"], 0.5), "dpos_p90_m": _q(r["dpos_m"], 0.9),
                "dv_median_mps": _q(r["dv_mps"], 0.5), "dv_p90_mps": _q(r["dv_mps"], 0.9),
            })  # fmt: skip
    return rows


def _q(a: np.ndarray, p: float) -> float:
    return float(np.quantile(a, p)) if a.size else float("nan")


def format_table(rows: list[dict]) -> str:
    lines = [
        "| model | horizon (s) | starts | position median (m) | position p90 (m) | "
        "speed median (m/s) | speed p90 (m/s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['horizon_s']:.0f} | {r['n']} | {r['dpos_median_m']:.2f} | "
            f"{r['dpos_p90_m']:.2f} | {r['dv_median_mps']:.2f} | {r['dv_p90_mps']:.2f} |"
        )
    return "\n".join(lines)
