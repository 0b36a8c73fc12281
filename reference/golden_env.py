"""Seeded generator of the environment golden rollouts (golden/env/<case>.npz + .json).

    python reference/golden_env.py --regen   # (re)write every golden file
    python reference/golden_env.py           # compare the current code with the stored files

Each case drives `RacingVectorEnv` (NextStep autoreset) with 3 cars for 150 steps on one
track (`oval`, or `redwood`, the first built-in test track that is not the oval), one
dynamics (`ode`, or `target` = TargetDynamics on its float64 NumPy backend) and one start
(`line` at rest, or `random` on the racing line at speed, seeded s + i per car). The actions
come from the reference driver plus seeded Gaussian noise; car 2 also steers hard left from
step 60 until it leaves the track, so every case holds a crash and its autoreset; with
max_episode_steps = 120 the other cars are truncated and restarted. The actions are stored
as the input: tests/test_env_golden.py replays them open loop and compares observations
(T+1, N, 125) float32, rewards, terminated/truncated and the infos of every step (the last
row is the final info) within the per-quantity tolerances of the sidecar.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pia.checkpoint import git_commit, versions
from pia.dynamics.target import TargetDynamics
from pia.env.driver import ReferenceDriver
from pia.env.observation import LAYOUT, LAYOUT_NAME
from pia.env.vector import RacingVectorEnv
from pia.track import BUILTIN_SPLITS, OVAL_NAME

ROOT = Path(__file__).resolve().parents[1]
GOLDEN_DIR = ROOT / "golden" / "env"
FORMAT = "pia-golden-env-v1"

ROAD_TRACK = next(t for t in BUILTIN_SPLITS["Test"] if t != OVAL_NAME)
"""The first built-in test track that is not the oval (redwood)."""
TRACKS = (OVAL_NAME, ROAD_TRACK)
DYNAMICS = ("ode", "target")
STARTS = ("line", "random")
NUM_CARS = 3
STEPS = 150
"""6 s at 25 Hz."""
MAX_EPISODE_STEPS = 120
"""Below STEPS, so cars that do not crash are truncated ('time_limit') and autoreset."""
ENV_SEED = 20261213
"""reset(seed=ENV_SEED): car i is seeded ENV_SEED + i (random start point and speed)."""
ACTION_SEED = 20261214
"""Seed of the action noise (one generator per case, offset by the case index)."""
NOISE_STD = (0.05, 0.3, 0.1)
"""Gaussian action noise per car, added to the reference driver's action, then clipped."""
EXCURSION_CAR, EXCURSION_STEP = 2, 60
"""From this step, this car's steer action is +1 (full left) until its first episode ends."""

INFO_KEYS = (
    "reason", "lap_count", "best_lap_s", "distance_m", "progress_m", "lap_progress",
    "episode_return", "episode_steps", "wheels_out", "grip",
)  # fmt: skip
"""Per-car info entries stored at every step (info_<key>, (T+1, N)); lap_times_s only at the
end (final_lap_times_s, (N, 128))."""
FINITE = ("actions", "obs", "reward", "info_distance_m", "info_progress_m", "info_episode_return")
"""Arrays that must hold no NaN/inf (best_lap_s and lap times are NaN before a lap)."""

_RAYS = np.array([c.name.startswith("ray_") for c in LAYOUT])
_DISCRETE = np.array([c.name.split("@")[0] in ("actualGear", "out_of_track") for c in LAYOUT])
OBS_GROUPS = {"obs:rays": _RAYS, "obs:discrete": _DISCRETE, "obs:dynamics": ~(_RAYS | _DISCRETE)}
"""Observation channels by tolerance group (masks over the 125 channels)."""


def _tol(atol: float, rtol: float, unit: str, reason: str) -> dict:
    return {"atol": atol, "rtol": rtol, "unit": unit, "reason": reason}


_EXACT = "a decision (termination, autoreset, lap, gearbox, wheel test): equal or wrong"
_SUMS = "float64 sums over <= 150 steps of values good to ~1e-9 (a 1e-7 m nudge moves them ~1e-7)"
TOLERANCE = {
    "obs:dynamics": _tol(
        1e-5,
        1e-6,
        "observation units (value / scale, pia.env.observation.LAYOUT); rtol dimensionless",
        "every channel but the rays, actualGear and out_of_track (gap and curvature too: "
        "float64 NumPy geometry): float64 values rounded to float32 by the env. Measured on "
        "every case, nudging the start pose (x, y by 1e-10 m, yaw 1e-13 rad, vx 1e-12 m/s) "
        "moves them <= 4e-9 after 150 open-loop steps, by 1e-7 m <= 1.2e-7 (float32 rounding "
        "flips); moving one car by 1 mm moves them up to 4e-5. 1e-5 passes last-ulp "
        "differences between NumPy builds and catches any real change",
    ),
    "obs:rays": _tol(
        5e-4,
        0.0,
        "observation units (m / 200): 5e-4 = 10 cm",
        "ray_0..ray_10 and their three past frames, from the float32 JAX kernel "
        "(pia.track.corridor) on ~1 km world coordinates: a ray is good to ~1e-4 m, and a "
        "ray grazing a wall amplifies that (measured: a 1 mm shift of the car moves one by "
        "26 cm, a 1e-7 m shift by 1 mm); XLA versions and CPUs (FMA) may change the last "
        "bits. Rays feed no state, so the error does not grow",
    ),
    "obs:discrete": _tol(0.0, 0.0, "observation units", "actualGear and out_of_track: " + _EXACT),
    "reward": _tol(
        1e-6,
        1e-6,
        "reward units (v_kmh (1 - alpha |gap|) / 300)",
        "float64 from the speed and gap of the observation (a 1e-7 m nudge: 1e-8)",
    ),
    "terminated": _tol(0, 0, "bool", _EXACT),
    "truncated": _tol(0, 0, "bool", _EXACT),
    "info_reason": _tol(0, 0, "-", _EXACT),
    "info_lap_count": _tol(0, 0, "laps", _EXACT),
    "info_episode_steps": _tol(0, 0, "steps", _EXACT),
    "info_wheels_out": _tol(0, 0, "wheels", _EXACT),
    "info_distance_m": _tol(1e-5, 0.0, "m", _SUMS),
    "info_progress_m": _tol(1e-5, 0.0, "m", _SUMS),
    "info_lap_progress": _tol(1e-8, 0.0, "lap fraction (1e-8 = 40 um on a 4 km lap)", _SUMS),
    "info_episode_return": _tol(1e-5, 1e-7, "reward units", _SUMS),
    "info_best_lap_s": _tol(1e-6, 0.0, "s", "interpolated crossing time; NaN before a lap"),
    "final_lap_times_s": _tol(1e-6, 0.0, "s", "as info_best_lap_s; NaN-padded"),
    "info_grip": _tol(1e-12, 0.0, "-", "surface grip multiplier (1 on 'optimal')"),
}
"""Per-quantity tolerances: |actual - golden| <= atol + rtol |golden|, NaN only where NaN;
atol = rtol = 0 means equal. Keys are the .npz names (obs split into its three groups)."""


@dataclass(frozen=True)
class Case:
    """One golden rollout."""

    track: str
    dynamics: str
    start: str
    index: int
    """Position in CASES: offsets the action-noise seed."""

    @property
    def name(self) -> str:
        return f"{self.track}_{self.dynamics}_{self.start}"


CASES = tuple(
    Case(t, d, s, i)
    for i, (t, d, s) in enumerate((t, d, s) for t in TRACKS for d in DYNAMICS for s in STARTS)
)
CASE_NAMES = tuple(c.name for c in CASES)


def make_env(case: Case) -> RacingVectorEnv:
    """The case's vector env; 'target' is TargetDynamics(backend='numpy'), the float64
    reference (the registry's default backend is JAX, equal to ~1e-11)."""
    dyn = TargetDynamics(backend="numpy") if case.dynamics == "target" else case.dynamics
    return RacingVectorEnv(
        NUM_CARS, track=case.track, dynamics=dyn, start=case.start,
        max_episode_steps=MAX_EPISODE_STEPS,
    )  # fmt: skip


def rollout(
    case: Case, actions: np.ndarray | None = None, seed: int = ENV_SEED, on_reset=None
) -> dict:
    """Run the case: replay `actions` (T, N, 3) open loop, or (None) generate them closed
    loop (driver + noise + excursion). Returns the arrays of the golden file.
    `on_reset(core)`, if given, runs after the first reset (tests perturb the cars there)."""
    env = make_env(case)
    driver = ReferenceDriver(env.core.track)
    rng = np.random.default_rng(ACTION_SEED + case.index)
    steps = STEPS if actions is None else len(actions)
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(env.core)
    out = {k: [] for k in ("actions", "obs", "reward", "terminated", "truncated")}
    infos = {k: [info[k]] for k in INFO_KEYS}
    out["obs"].append(obs)
    first_episode = np.ones(NUM_CARS, dtype=bool)
    for t in range(steps):
        if actions is None:
            a = driver.act(env.core) + np.asarray(NOISE_STD)[:, None] * rng.standard_normal(
                (NUM_CARS, 3)
            )
            if t >= EXCURSION_STEP and first_episode[EXCURSION_CAR]:
                a[EXCURSION_CAR, 0] = 1.0
            a = np.clip(a, -1.0, 1.0)
        else:
            a = actions[t]
        obs, r, term, trunc, info = env.step(a)
        first_episode &= ~(term | trunc)
        for k, v in zip(out, (a, obs, r, term, trunc), strict=True):
            out[k].append(v)
        for k in INFO_KEYS:
            infos[k].append(info[k])
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays.update({f"info_{k}": np.asarray(v) for k, v in infos.items()})
    arrays["final_lap_times_s"] = np.asarray(info["lap_times_s"])
    return arrays


def load(case: Case) -> tuple[dict, dict[str, np.ndarray]]:
    """(sidecar, arrays) of a stored case."""
    path = GOLDEN_DIR / f"{case.name}.npz"
    meta = json.loads(path.with_suffix(".json").read_text())
    with np.load(path, allow_pickle=False) as z:
        return meta, {k: z[k] for k in z.files}


STEP_ROWS = ("reward", "terminated", "truncated")
"""(T, N) arrays: row j belongs to step j + 1 (obs and info rows: row k is after step k)."""


def _where(key: str, idx: tuple[int, ...]) -> str:
    """'step k, car i[, channel]', k counted from 1 (0 = the reset observation)."""
    if key == "final_lap_times_s":
        return f"car {idx[0]}, lap {idx[1]}"
    where = f"step {idx[0] + (key in STEP_ROWS)}, car {idx[1]}"
    return where + f", {LAYOUT[idx[2]].name}" if key == "obs" else where


def _compare(key: str, g: np.ndarray, a: np.ndarray, tol: dict, mask=None) -> str | None:
    """One quantity (channels `mask` of the last axis, if given) against its tolerance."""
    if mask is not None:
        g, a = np.where(mask, g, 0), np.where(mask, a, 0)
    if tol["atol"] == 0 and tol["rtol"] == 0:
        bad, worst = g != a, "must be equal"
    else:
        g64, a64 = g.astype(np.float64), a.astype(np.float64)
        gnan, anan = np.isnan(g64), np.isnan(a64)
        diff = np.abs(np.where(gnan | anan, 0.0, a64 - g64))
        bad = (gnan != anan) | (diff > tol["atol"] + tol["rtol"] * np.abs(np.nan_to_num(g64)))
        worst = f"max |diff| {diff.max():.3g}, atol {tol['atol']:g}, rtol {tol['rtol']:g}"
    if not bad.any():
        return None
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    return (
        f"{key}: {int(bad.sum())} values off ({worst}), first at "
        f"{_where(key.split(':')[0], first)}: {a[first]!r} vs golden {g[first]!r}"
    )


def mismatch(golden: dict, actual: dict, tol: dict = TOLERANCE) -> str | None:
    """None if every stored output of `actual` agrees with `golden` within `tol`, else each
    quantity that differs: how many values, the worst difference and the first place (step,
    car, channel)."""
    msgs = []
    for key in sorted(set(golden) - {"actions"}):
        g, a = golden[key], actual.get(key)
        if a is None or a.shape != g.shape:
            msgs.append(f"{key}: {'missing' if a is None else a.shape} vs golden {g.shape}")
        elif key == "obs":
            msgs += [_compare(k, g, a, tol[k], m) for k, m in OBS_GROUPS.items()]
        else:
            msgs.append(_compare(key, g, a, tol[key]))
    return "\n".join(m for m in msgs if m) or None


def replay(case: Case, golden: dict, seed: int = ENV_SEED, on_reset=None) -> dict:
    """The case rerun open loop on the stored actions."""
    return rollout(case, golden["actions"], seed=seed, on_reset=on_reset)


def track_digest(track) -> str:
    """Short SHA-256 of the track geometry (centerline, widths, racing line) rounded to
    0.1 mm: identifies the track the file was made on, robust to last-ulp differences."""
    parts = (track.centerline.xy, track.width_left_m, track.width_right_m, track.raceline.xy)
    blob = b"".join(np.round(np.asarray(p, np.float64), 4).tobytes() for p in parts)
    return hashlib.sha256(blob).hexdigest()[:16]


def review(arrays: dict) -> dict:
    """Plain-number summary for a human reviewer (the test reads the .npz, not this)."""
    speed = arrays["obs"][..., 0].astype(np.float64) * LAYOUT[0].scale
    ends = np.argwhere(arrays["terminated"] | arrays["truncated"])
    return {
        "max_speed_mps": [round(float(v), 3) for v in speed.max(axis=0)],
        "max_episode_distance_m": [round(float(v), 3) for v in arrays["info_distance_m"].max(0)],
        "episode_ends": [
            {"step": int(t) + 1, "car": int(i), "reason": str(arrays["info_reason"][t + 1, i])}
            for t, i in ends
        ],
        "final_reason": [str(r) for r in arrays["info_reason"][-1]],
        "final_distance_m": [round(float(v), 3) for v in arrays["info_distance_m"][-1]],
        "finite": bool(all(np.isfinite(arrays[k]).all() for k in FINITE)),
    }


def sidecar(case: Case, arrays: dict, env: RacingVectorEnv) -> dict:
    return {
        "format": FORMAT,
        "generator": "reference/golden_env.py --regen",
        "case": {
            "name": case.name,
            "track": case.track,
            "dynamics": case.dynamics,
            "dynamics_model": "TargetDynamics(backend='numpy')"
            if case.dynamics == "target"
            else "pia.dynamics.ode.OdeDynamics()",
            "start": case.start,
            "num_cars": NUM_CARS,
            "steps": STEPS,
            "autoreset_mode": "NextStep",
            "env_seed": ENV_SEED,
            "env_seed_rule": "reset(seed=env_seed) once; car i uses env_seed + i",
            "action_seed": ACTION_SEED + case.index,
            "actions": "stored input; generated as clip(ReferenceDriver(track).act(core) + "
            "noise_std[i] * N(0, 1), -1, 1) with numpy default_rng(action_seed), one "
            "(N, 3) draw per step; car 2 steers +1 from step 60 until its first episode ends",
            "noise_std": list(NOISE_STD),
        },
        "env_config": asdict(env.core.cfg),
        "observation_layout": LAYOUT_NAME,
        "track": {
            "name": case.track,
            "length_m": env.core.length_m,
            "digest": track_digest(env.core.track),
        },
        "params_digest": env.core.dynamics.params_digest(),
        "arrays": {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in arrays.items()},
        "units": {
            "actions": "[steer, throttle, brake] deltas in [-1, 1] (pia.env.actions)",
            "obs": "observation units: value / scale per channel of pia.env.observation.LAYOUT; "
            "row t follows t actions, row 0 is the reset observation; after an episode "
            "ends the next row is the car's reset observation (NextStep)",
            "reward": "v_kmh (1 - alpha |gap|) / 300; 0 on an autoreset step",
            "terminated, truncated": "bool, (T, N)",
            "info_<key>": "the vector env's info at reset (row 0) and after every step: "
            "distance_m, progress_m m; best_lap_s s (NaN before a lap); lap_progress, grip -; "
            "episode_return reward units; reason '', 'crash', 'low_speed', 'time_limit'",
            "final_lap_times_s": "s, NaN-padded (N, 128), the last step's info",
        },
        "tolerance": TOLERANCE,
        "review": review(arrays),
        "versions": versions(),
        "git_commit": git_commit(ROOT),
    }


def regen() -> None:
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    for case in CASES:
        arrays = rollout(case)
        path = GOLDEN_DIR / f"{case.name}.npz"
        np.savez_compressed(path, **arrays)
        meta = sidecar(case, arrays, make_env(case))
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"wrote {path.relative_to(ROOT)} obs {arrays['obs'].shape}")


def check() -> int:
    failures = 0
    for case in CASES:
        _, golden = load(case)
        msg = mismatch(golden, replay(case, golden))
        print(msg and f"{case.name}:\n{msg}" or f"ok golden/env/{case.name}")
        failures += msg is not None
    return failures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regen", action="store_true", help="overwrite the golden files")
    args = ap.parse_args()
    if args.regen:
        regen()
    else:
        sys.exit(1 if check() else 0)


if __name__ == "__main__":
    main()
