"""Golden set `env`: rollouts of the racing environment on golden tracks.

    golden/env/<track>_<dynamics>_<start>.npz   actions (input), observations, rewards,
                                                terminated/truncated, infos of every step

Each case drives `RacingVectorEnv` (NextStep autoreset) with 3 cars for 150 steps on the
track stored in golden/track/<track>.npz (`oval`, or `redwood`, the first built-in test
track that is not the oval; loaded with pia.golden.track.load_track_file, so neither this
file nor a port depends on rebuilding the racing line), one dynamics (`ode`, or `target` =
TargetDynamics on its float64 NumPy backend) and one start (`line` at rest, or `random` on
the racing line at speed, seeded s + i per car). The actions come from the reference driver
plus seeded Gaussian noise; car 2 also steers hard left from step 60 until it leaves the
track, so every case holds a crash and its autoreset; with max_episode_steps = 120 the other
cars are truncated and restarted. A check replays the stored actions open loop and compares
observations (T+1, N, 125) float32, rewards, terminated/truncated and the infos of every step
(the last row is the final info) within the per-quantity tolerances below.

The `random` cases also store, as inputs, every start the env drew from its generators
(`start_*`, one row per reset in obs-row order: the first reset and each autoreset; see
`start_draws`), so a port without NumPy's PCG64 places its cars from them instead of drawing.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np

from pia.golden.compare import tolerance
from pia.golden.files import GoldenFile
from pia.golden.track import load_track_file

ROAD_TRACK = "redwood"
"""The first built-in test track that is not the oval (checked in `build`)."""
TRACKS = ("oval", ROAD_TRACK)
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


START_ARRAYS = (
    "start_row", "start_car", "start_u", "start_raceline_s_m", "start_xy_m", "start_yaw_rad",
    "start_speed_mps",
)  # fmt: skip
"""The starts of a `random` case (inputs), one row per reset: obs row and car of the reset
observation, the two uniforms drawn, and the pose and speed the env made of them."""


def obs_groups() -> dict[str, list[int]]:
    """Observation channels by tolerance group: rays, discrete (gear, out-of-track flag),
    and the rest (dynamics, gap, curvature)."""
    from pia.env.observation import LAYOUT

    rays = [i for i, c in enumerate(LAYOUT) if c.name.startswith("ray_")]
    discrete = [
        i for i, c in enumerate(LAYOUT) if c.name.split("@")[0] in ("actualGear", "out_of_track")
    ]
    rest = [i for i in range(len(LAYOUT)) if i not in rays and i not in discrete]
    return {"obs:dynamics": rest, "obs:rays": rays, "obs:discrete": discrete}


STARTS_NOTE = (
    "start_* (inputs): every start the env drew, one row per reset sorted by (start_row, "
    "start_car): the first reset (row 0) and each NextStep autoreset (the row whose "
    "info_episode_steps is 0). Car i's generator is numpy default_rng(env_seed + i); each of "
    "its resets draws u = random(2) (start_u); the car starts on the racing line at "
    "start_raceline_s_m = u[0] x raceline length (start_xy_m, heading start_yaw_rad) at "
    "start_speed_mps = (lo + (hi - lo) u[1]) x reference speed, in the start gear for that "
    "speed, off the start line (its first crossing starts lap timing). A port without PCG64 "
    "resets car start_car[j] at obs row start_row[j] to that pose and speed"
)
_EXACT = "a decision (termination, autoreset, lap, gearbox, wheel test): equal or wrong"
_SUMS = "float64 sums over <= 150 steps of values good to ~1e-9 (a 1e-7 m nudge moves them ~1e-7)"


def tolerances() -> dict[str, dict]:
    """Per-quantity tolerances (keys: the .npz names, obs split into its three groups)."""
    groups = obs_groups()
    return {
        "obs:dynamics": tolerance(
            1e-5,
            1e-6,
            "observation units (value / scale, pia.env.observation.LAYOUT)",
            "every channel but the rays, actualGear and out_of_track (gap and curvature too: "
            "float64 NumPy geometry): float64 values rounded to float32 by the env. Measured "
            "on every case, nudging the start pose (x, y by 1e-10 m, yaw 1e-13 rad, vx 1e-12 "
            "m/s) moves them <= 4e-9 after 150 open-loop steps, by 1e-7 m <= 1.2e-7 (float32 "
            "rounding flips); moving one car by 1 mm moves them up to 4e-5. 1e-5 passes "
            "last-ulp differences between NumPy builds and catches any real change",
            last_axis=groups["obs:dynamics"],
        ),
        "obs:rays": tolerance(
            5e-4,
            0.0,
            "observation units (m / 200): 5e-4 = 10 cm",
            "ray_0..ray_10 and their three past frames, from the float32 JAX kernel "
            "(pia.track.corridor) on ~1 km world coordinates: a ray is good to ~1e-4 m, and "
            "a ray grazing a wall amplifies that (measured: a 1 mm shift of the car moves one "
            "by 26 cm, a 1e-7 m shift by 1 mm); XLA versions and CPUs (FMA) may change the "
            "last bits. Rays feed no state, so the error does not grow",
            last_axis=groups["obs:rays"],
        ),
        "obs:discrete": tolerance(
            0,
            0,
            "observation units",
            "actualGear and out_of_track: " + _EXACT,
            last_axis=groups["obs:discrete"],
        ),  # fmt: skip
        "reward": tolerance(
            1e-6,
            1e-6,
            "reward units (v_kmh (1 - alpha |gap|) / 300)",
            "float64 from the speed and gap of the observation (a 1e-7 m nudge: 1e-8)",
        ),
        "terminated": tolerance(0, 0, "bool", _EXACT),
        "truncated": tolerance(0, 0, "bool", _EXACT),
        "info_reason": tolerance(0, 0, "-", _EXACT),
        "info_lap_count": tolerance(0, 0, "laps", _EXACT),
        "info_episode_steps": tolerance(0, 0, "steps", _EXACT),
        "info_wheels_out": tolerance(0, 0, "wheels", _EXACT),
        "info_distance_m": tolerance(1e-5, 0.0, "m", _SUMS),
        "info_progress_m": tolerance(1e-5, 0.0, "m", _SUMS),
        "info_lap_progress": tolerance(1e-8, 0.0, "lap fraction (1e-8 = 40 um on 4 km)", _SUMS),
        "info_episode_return": tolerance(1e-5, 1e-7, "reward units", _SUMS),
        "info_best_lap_s": tolerance(
            1e-6, 0.0, "s", "interpolated crossing time; NaN before a lap"
        ),
        "final_lap_times_s": tolerance(1e-6, 0.0, "s", "as info_best_lap_s; NaN-padded"),
        "info_grip": tolerance(1e-12, 0.0, "-", "surface grip multiplier (1 on 'optimal')"),
    }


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

    @property
    def path(self) -> str:
        return f"env/{self.name}"


CASES = tuple(
    Case(t, d, s, i)
    for i, (t, d, s) in enumerate((t, d, s) for t in TRACKS for d in DYNAMICS for s in STARTS)
)
CASE_NAMES = tuple(c.name for c in CASES)


def make_env(case: Case):
    """The case's vector env on the golden track; 'target' is TargetDynamics(backend=
    'numpy'), the float64 reference (the registry's default backend is JAX, equal to
    ~1e-11)."""
    from pia.dynamics.target import TargetDynamics
    from pia.env.vector import RacingVectorEnv

    dyn = TargetDynamics(backend="numpy") if case.dynamics == "target" else case.dynamics
    return RacingVectorEnv(
        NUM_CARS, track=load_track_file(case.track), dynamics=dyn, start=case.start,
        max_episode_steps=MAX_EPISODE_STEPS,
    )  # fmt: skip


def rollout(
    case: Case, actions: np.ndarray | None = None, seed: int = ENV_SEED, on_reset=None
) -> dict[str, np.ndarray]:
    """Run the case: replay `actions` (T, N, 3) open loop, or (None) generate them closed
    loop (driver + noise + excursion). Returns the arrays of the golden file.
    `on_reset(core)`, if given, runs after the first reset (tests perturb the cars there)."""
    from pia.env.driver import ReferenceDriver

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
            noise = np.asarray(NOISE_STD)[:, None] * rng.standard_normal((NUM_CARS, 3))
            a = driver.act(env.core) + noise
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


def _generator_copy(gen: np.random.Generator) -> np.random.Generator:
    """A generator at `gen`'s state (drawing from it leaves `gen` as it is)."""
    copy = np.random.Generator(np.random.PCG64())
    copy.bit_generator.state = gen.bit_generator.state
    return copy


def start_draws(case: Case, arrays: dict, seed: int = ENV_SEED) -> dict[str, np.ndarray]:
    """The starts of a rollout (`START_ARRAYS`; empty for a `line` case, which draws
    nothing): one row per reset, sorted by obs row then car. The resets are the rows whose
    info_episode_steps is 0 (row 0 and each NextStep autoreset); car i's k-th reset is its
    k-th draw. The draws are redone on a fresh env of the case seeded as `rollout` seeds it
    (car i: default_rng(seed + i)): the two uniforms u read from a copy of the car's
    generator, then the env's own `core.start_poses([i])` turns them into the pose."""
    if case.start != "random":
        return {}
    rows, cars = np.nonzero(np.asarray(arrays["info_episode_steps"]) == 0)
    order = np.lexsort((cars, rows))
    rows, cars = rows[order].astype(np.int64), cars[order].astype(np.int64)
    core = make_env(case).core
    core.seed([seed + i for i in range(NUM_CARS)])
    u, xy, yaw, speed = [], [], [], []
    for car in cars:
        u.append(_generator_copy(core.rngs[car]).random(2))
        car_xy, car_yaw, car_speed, on_line = core.start_poses(np.array([car]))
        if on_line[0]:
            raise RuntimeError(f"{case.name}: a random start on the line (car {car})")
        xy.append(np.asarray(car_xy, np.float64)[0])
        yaw.append(np.asarray(car_yaw, np.float64)[0])
        speed.append(np.asarray(car_speed, np.float64)[0])
    u = np.asarray(u, np.float64).reshape(-1, 2)
    return {
        "start_row": rows,
        "start_car": cars,
        "start_u": u,
        "start_raceline_s_m": u[:, 0] * float(core.track.raceline.length_m),
        "start_xy_m": np.asarray(xy, np.float64).reshape(-1, 2),
        "start_yaw_rad": np.asarray(yaw, np.float64),
        "start_speed_mps": np.asarray(speed, np.float64),
    }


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
    from pia.env.observation import LAYOUT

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


def array_info() -> dict[str, dict]:
    """Units, axes and labels of every array."""
    from pia.env.observation import LAYOUT

    step, act = ["step", "car"], ["action", "car"]
    info = {
        "actions": {
            "unit": "[steer, throttle, brake] deltas in [-1, 1] (pia.env.actions)",
            "axes": ["action", "car", "input"],
            "labels": {"input": ["steer", "throttle", "brake"]},
        },
        "obs": {
            "unit": "observation units: value / scale per channel of "
            "pia.env.observation.LAYOUT; row t follows t actions, row 0 is the reset "
            "observation; after an episode ends the next row is the car's reset "
            "observation (NextStep)",
            "axes": ["step", "car", "channel"],
            "labels": {"channel": [c.name for c in LAYOUT]},
        },
        "reward": {"unit": "v_kmh (1 - alpha |gap|) / 300; 0 on an autoreset step", "axes": act},
        "terminated": {"unit": "bool; row t is the outcome of action t", "axes": act},
        "truncated": {"unit": "bool; row t is the outcome of action t", "axes": act},
        "final_lap_times_s": {
            "unit": "s, NaN-padded: the last step's info lap_times_s",
            "axes": ["car", "lap"],
        },
        "start_row": {
            "unit": "obs row of the reset observation (0, or an autoreset row)",
            "axes": ["reset"],
        },
        "start_car": {"unit": "car", "axes": ["reset"]},
        "start_u": {
            "unit": "uniforms in [0, 1): the car generator's next random(2)",
            "axes": ["reset", "draw"],
            "labels": {"draw": ["raceline_fraction", "speed_fraction"]},
        },
        "start_raceline_s_m": {
            "unit": "m, racing-line arclength = u[0] x raceline length",
            "axes": ["reset"],
        },
        "start_xy_m": {
            "unit": "m, world position of the CoG (on the racing line)",
            "axes": ["reset", "coordinate"],
            "labels": {"coordinate": ["x", "y"]},
        },
        "start_yaw_rad": {"unit": "rad, the racing line's heading there", "axes": ["reset"]},
        "start_speed_mps": {
            "unit": "m/s, (lo + (hi - lo) u[1]) x the reference speed at start_raceline_s_m "
            "(env_config.random_start_speed_frac = [lo, hi]); vx = speed, vy = r = 0",
            "axes": ["reset"],
        },
    }
    units = {
        "reason": "'', 'crash', 'low_speed' or 'time_limit'",
        "lap_count": "laps",
        "best_lap_s": "s, NaN before a lap",
        "distance_m": "m",
        "progress_m": "m",
        "lap_progress": "lap fraction",
        "episode_return": "reward units",
        "episode_steps": "steps",
        "wheels_out": "wheels",
        "grip": "-",
    }
    for k in INFO_KEYS:
        info[f"info_{k}"] = {"unit": f"{units[k]}; row 0 at reset, row t after action t - 1",
                             "axes": step}  # fmt: skip
    return info


def build() -> list[GoldenFile]:
    from pia.env.observation import LAYOUT_NAME
    from pia.track import BUILTIN_SPLITS, OVAL_NAME

    first_road = next(t for t in BUILTIN_SPLITS["Test"] if t != OVAL_NAME)
    if (OVAL_NAME, first_road) != TRACKS:
        raise RuntimeError(f"env golden tracks {TRACKS} are not (oval, {first_road!r})")
    files = []
    for case in CASES:
        arrays = rollout(case)
        starts = start_draws(case, arrays)
        arrays.update(starts)
        core = make_env(case).core
        files.append(
            GoldenFile(
                path=case.path,
                description=(
                    f"RacingVectorEnv of {NUM_CARS} cars, {STEPS} steps on the golden track "
                    f"golden/track/{case.track}.npz, {case.dynamics} dynamics, start "
                    f"{case.start!r}: replay the actions and compare observations, rewards, "
                    "flags and infos of every step"
                ),
                arrays=arrays,
                inputs=("actions", *starts),
                tolerances=tolerances(),
                case={
                    "name": case.name,
                    "track": case.track,
                    "track_file": f"track/{case.track}.npz",
                    "track_length_m": core.length_m,
                    "track_digest": track_digest(core.track),
                    "dynamics": case.dynamics,
                    "dynamics_model": "TargetDynamics(backend='numpy')"
                    if case.dynamics == "target"
                    else "pia.dynamics.ode.OdeDynamics()",
                    "params_digest": core.dynamics.params_digest(),
                    "start": case.start,
                    "num_cars": NUM_CARS,
                    "steps": STEPS,
                    "autoreset_mode": "NextStep",
                    "env_seed": ENV_SEED,
                    "env_seed_rule": "reset(seed=env_seed) once; car i uses env_seed + i",
                    **({"starts": STARTS_NOTE} if starts else {}),
                    "action_seed": ACTION_SEED + case.index,
                    "actions": "stored input; generated as clip(ReferenceDriver(track).act("
                    "core) + noise_std[i] * N(0, 1), -1, 1) with numpy default_rng("
                    "action_seed), one (N, 3) draw per step; car 2 steers +1 from step 60 "
                    "until its first episode ends",
                    "noise_std": list(NOISE_STD),
                    "env_config": asdict(core.cfg),
                    "observation_layout": LAYOUT_NAME,
                    "review": review(arrays),
                },
                array_info=array_info(),
            )
        )
    return files
