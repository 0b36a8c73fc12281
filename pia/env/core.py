"""The racing env core: N cars on one track as pure functions over frozen params and a
state NamedTuple (gymnax/brax style), in NumPy.

    params = make_params(track, dynamics, num_cars, cfg)     # frozen: EnvParams
    state, obs, info = reset(params, seeds)                   # a new session: EnvState
    state, obs, reward, terminated, truncated, info = step(params, state, actions)
    state, obs, info = reset(params, state)                   # next episode, same session
    state, obs, info = reset(params, state, cars=[2])         # only car 2 (autoreset)

One `step` = actions -> held control (delta integration) -> dynamics step (25 Hz) ->
automatic gearbox -> geometry (projection, rays, curvature, wheels) -> reward, laps,
termination -> the 125-channel observation. Cars that are done stay frozen until reset.

Purity: `reset` and `step` never write to their inputs (params, state, actions). The state
they return holds new arrays for every field the call writes and shares the fields it does
not (e.g. `grip_scale` in a step); treat states as values: to change one, `_replace` a
field with a new array. Randomness is data: `EnvState.key` holds each car's two PCG64
generator states, so a state copied (`copy_state`) and stepped twice gives the same result,
and `reset` with the same seeds gives the same state.

`RacingCore` is the thin mutable wrapper (it holds `params` and `state` and calls these
functions); `RacingEnv` (racing.py) is it with N = 1 and `RacingVectorEnv` (vector.py) with
N, so the vector env equals N single envs by construction (bit for bit up to 8 cars, where
both run the fast layer; above, to its tolerances: reference/env.md, "The fast layer of a
step"). reference/env.md, "The pure core", has the params, the state and the wrappers.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium
import numpy as np

from pia.dynamics.gearbox import shift, start_gear
from pia.dynamics.protocol import CONTROL_DT_S, Dynamics, Telemetry
from pia.env import actions as act
from pia.env import laps
from pia.env import observation as ob
from pia.env.config import REASONS, EnvConfig
from pia.env.speed_profile import reference_speed
from pia.params import F3, CarParams

_REASON_NAMES = np.array(REASONS)
WHEEL_TEST_MARGIN_M = 3.0
"""Cars whose centre is further than this inside both borders skip the wheel test: 1.83 m
of wheel reach (Table 3 l_f, track width) + 1.17 m for border-width changes along s."""
MAX_LAPS = 128
"""Lap-time slots kept per car (600 s episodes of >= 5 s laps); count and best go beyond."""
GRIP_STREAM = 0x67726970
"""Second word of each car's grip-generator seed [seed, GRIP_STREAM] ('grip' in ASCII): the
grip scale has a stream of its own, so drawing it leaves the car's start poses (and all
else its generator draws) as they are without the grip family."""


class ResetNeeded(gymnasium.error.ResetNeeded, RuntimeError):
    """step() (or render()) called before reset(), or after the episode ended (gymnasium's
    ResetNeeded; also a RuntimeError, which the single env raised before)."""


# -- batch buckets -------------------------------------------------------------------------
def bucket_size(k: int) -> int:
    """The next power of two >= k: batch sizes handed to dynamics and track queries.

    Jitted kernels (the track's JAX projection and rays, a JAX dynamics backend) compile
    once per input shape; as cars end and restart, the number of live cars changes every
    step, so without buckets every new count would trigger a compilation."""
    return 1 << max(k - 1, 0).bit_length()


def bucketed(fn, batch: tuple, *rest, **kwargs):
    """fn(*batch, *rest, **kwargs) with the batch arrays (leading axis K; None passes) padded
    to bucket_size(K) by repeating row 0, and every output cut back to K rows."""
    k = next(a for a in batch if a is not None).shape[0]
    size = bucket_size(k)
    if size == k:
        return fn(*batch, *rest, **kwargs)
    padded = [
        None if a is None else np.concatenate([a, np.repeat(a[:1], size - k, axis=0)])
        for a in batch
    ]
    return _cut(fn(*padded, *rest, **kwargs), k)


def _cut(out, k: int):
    if isinstance(out, np.ndarray):
        return out[:k]
    if dataclasses.is_dataclass(out):
        return dataclasses.replace(
            out, **{f.name: np.asarray(getattr(out, f.name))[:k] for f in dataclasses.fields(out)}
        )
    if isinstance(out, tuple):
        parts = [_cut(np.asarray(x), k) for x in out]
        return type(out)(*parts) if hasattr(out, "_fields") else tuple(parts)
    raise TypeError(f"cannot cut a batch output of type {type(out).__name__}")


# -- formulas --------------------------------------------------------------------------------
def wheel_body(lf_m: float, lr_m: float, tw_m: float) -> np.ndarray:
    """Body-frame positions (4, 2) [forward, left] of the fl, fr, rl, rr wheel centres:
    axles at +lf and -lr from the CoG (Table 3), wheels at +-tw/2 (left positive)."""
    return np.array([[lf_m, 0.5 * tw_m], [lf_m, -0.5 * tw_m],
                     [-lr_m, 0.5 * tw_m], [-lr_m, -0.5 * tw_m]])  # fmt: skip


def wheel_positions(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, lf_m: float, lr_m: float, tw_m: float
) -> np.ndarray:
    """World positions (N, 4, 2) of the fl, fr, rl, rr wheel centres (`wheel_body`)."""
    bx, by = wheel_body(lf_m, lr_m, tw_m).T
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    return np.stack([x_m[:, None] + c * bx - s * by, y_m[:, None] + s * bx + c * by], axis=-1)


def reward(speed_mps: np.ndarray, gap_m: np.ndarray, alpha_per_m: float) -> np.ndarray:
    """r = v_kmh (1 - alpha |d|) / 300 (ACGym get_reward; Appendix B.3), unclipped (N,)."""
    return 3.6 * speed_mps * (1.0 - alpha_per_m * np.abs(gap_m)) / 300.0


# -- randomness as data ----------------------------------------------------------------------
RNG_WORDS = 6
"""uint64 words of one PCG64 generator state: state (hi, lo), increment (hi, lo),
has_uint32, uinteger (numpy's `PCG64.state`, exactly)."""
START_RNG, GRIP_RNG = 0, 1
"""The two generators of a car in `EnvState.key[i]`: start poses ('random', 'mixed'), and
the grip scale (seeded [seed, GRIP_STREAM])."""
_M64 = (1 << 64) - 1
_scratch = threading.local()


def _words(state: dict) -> list[int]:
    s = state["state"]
    return [s["state"] >> 64, s["state"] & _M64, s["inc"] >> 64, s["inc"] & _M64,
            state["has_uint32"], state["uinteger"]]  # fmt: skip


def _bit_state(words: np.ndarray) -> dict:
    w = [int(x) for x in words]
    return {"bit_generator": "PCG64", "state": {"state": (w[0] << 64) | w[1],
            "inc": (w[2] << 64) | w[3]}, "has_uint32": w[4], "uinteger": w[5]}  # fmt: skip


def make_key(seeds: Sequence[int | None]) -> np.ndarray:
    """Generator states (N, 2, RNG_WORDS) uint64 of N cars seeded with `seeds` (one int >= 0
    or None each): car i's start generator is numpy's default_rng(seed) and its grip
    generator default_rng([seed, GRIP_STREAM]); None draws fresh OS entropy for both."""
    key = np.empty((len(seeds), 2, RNG_WORDS), dtype=np.uint64)
    for i, s in enumerate(seeds):
        key[i, START_RNG] = _words(np.random.default_rng(s).bit_generator.state)
        grip_seed = None if s is None else [s, GRIP_STREAM]
        key[i, GRIP_RNG] = _words(np.random.default_rng(grip_seed).bit_generator.state)
    return key


def generator(words: np.ndarray) -> np.random.Generator:
    """A numpy Generator at the state `words` (RNG_WORDS,): a copy, drawing from it leaves
    the key as it is."""
    bits = np.random.PCG64()
    bits.state = _bit_state(words)
    return np.random.Generator(bits)


def _draw(key: np.ndarray, car: int, stream: int, count: int | None) -> np.ndarray | float:
    """`count` uniforms in [0, 1) (one float for None) from generator `stream` of `car`,
    advancing key[car, stream] in place (`key` is the caller's own copy)."""
    gen = getattr(_scratch, "gen", None)
    if gen is None:  # one scratch generator per thread, its state overwritten each draw
        gen = _scratch.gen = np.random.Generator(np.random.PCG64(0))
    gen.bit_generator.state = _bit_state(key[car, stream])
    u = gen.random(count)
    key[car, stream] = _words(gen.bit_generator.state)
    return u


# -- params ----------------------------------------------------------------------------------
class Raceline(NamedTuple):
    """Tables of the track's racing line the core reads (read-only float64 arrays)."""

    s_m: np.ndarray
    """(M,) node arclengths, m."""
    xy: np.ndarray
    """(M, 2) node positions, m."""
    length_m: float
    heading_rad: np.ndarray
    """(M,) tangent direction at the nodes (exact on a circle)."""
    vref_mps: np.ndarray
    """(M,) the mu = 1.0 reference speed profile (flying and random starts)."""


@dataclass(frozen=True, eq=False)
class EnvParams:
    """Everything a step reads that is not the cars' state; built once by `make_params`.

    The arrays are read-only copies: nothing a step does changes the params."""

    track: Any
    """pia.track.Track (or anything with racing.TRACK_ATTRIBUTES)."""
    dynamics: Dynamics
    num_cars: int
    """N, the batch size."""
    cfg: EnvConfig
    car: CarParams
    """The car the env places and tests for wheels out: the dynamics' own `params` (its
    gear ratios, final drive and wheel radius give the start gear; l_f and l_r the wheel
    positions), F3 for a dynamics without one."""
    length_m: float
    """Centreline length, m."""
    raceline: Raceline
    line_raceline_s_m: float
    """Racing-line arclength at the start line."""
    grid_xy: np.ndarray
    """(2,) the grid slot: the centreline at the start line (standing starts)."""
    grid_yaw_rad: float
    fused: Any = None
    """pia.track.fused.FusedQueries: every track query of a step in one call (the fast
    layer, `queries`), or None: the track's own queries one by one (the spec)."""
    fused_step: Any = None
    """pia.env.fused_step.FusedStep: the dynamics period, its telemetry and the queries in
    one call, where the queries are fused and the dynamics offers a JAX model; else None."""

    dt_s = CONTROL_DT_S
    """Control period, s (25 Hz)."""

    @functools.cached_property
    def wheel_body_m(self) -> np.ndarray:
        """(4, 2) body-frame wheel centres of `car` on cfg.track_width_m (`wheel_body`)."""
        return wheel_body(self.car.lf_m, self.car.lr_m, self.cfg.track_width_m)

    @property
    def low_steps(self) -> int:
        """Steps below the low-speed threshold that end an episode (cfg.low_speed_rule)."""
        return int(round(self.cfg.low_speed_s / self.dt_s))

    @property
    def grace_steps(self) -> int:
        """Steps after which the low-speed clock is armed anyway (cfg.low_speed_grace_s)."""
        return int(round(self.cfg.low_speed_grace_s / self.dt_s))

    def with_config(self, **fields: Any) -> EnvParams:
        """New params with these EnvConfig fields replaced (the track tables are shared)."""
        return dataclasses.replace(self, cfg=dataclasses.replace(self.cfg, **fields))


def car_of(dynamics) -> CarParams:
    """The CarParams a dynamics object carries (`dynamics.params`), else F3."""
    params = getattr(dynamics, "params", None)
    return params if isinstance(params, CarParams) else F3


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=np.float64)  # a copy: the track's own arrays stay writable
    out.flags.writeable = False
    return out


QUERIES = ("auto", "fused", "reference")
"""How a step asks the track (`make_params(queries=...)`): 'fused', one jitted call for
all of a step's queries of up to FUSED_MAX_CARS cars (pia.track.fused, equal to the spec at
a stated tolerance; with the dynamics' period too where it has a JAX model); 'reference',
the track's NumPy/JAX queries one by one (the spec); 'auto', fused for up to FUSED_MAX_CARS
cars on a pia.track.Track (where one call per step is what a car costs), else reference.
The fused program compiles on an env's first step (seconds, once per process and track):
'reference' for a script of a few steps."""


def _fused_queries(track, num_cars: int, queries: str):
    from pia.track.fused import FUSED_MAX_CARS, FusedQueries

    if queries not in QUERIES:
        raise ValueError(f"queries={queries!r}: choose one of {QUERIES}")
    supported = FusedQueries.supports(track)
    if queries == "fused" and not supported:
        raise ValueError(
            f"queries='fused' needs a pia.track.Track (centerline, corridor, widths); "
            f"got {type(track).__name__}"
        )
    if queries == "fused" and num_cars > FUSED_MAX_CARS:
        raise ValueError(
            f"queries='fused' takes at most {FUSED_MAX_CARS} cars, got {num_cars}: use 'auto'"
        )
    if queries == "reference" or not supported or num_cars > FUSED_MAX_CARS:
        return None
    cached = track.__dict__.get("_fused_queries")  # the device tables, built once per track
    if cached is None:
        cached = FusedQueries(
            track, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M, ob.CURVATURE_AHEAD_M, WHEEL_TEST_MARGIN_M
        )
        track.__dict__["_fused_queries"] = cached
    return cached


def make_params(
    track, dynamics: Dynamics, num_cars: int, cfg: EnvConfig | None = None,
    queries: str = "auto",
) -> EnvParams:  # fmt: skip
    """The frozen params of N = `num_cars` cars on `track` driven by `dynamics`, the car
    taken from the dynamics (`car_of`); `queries` how a step asks the track (QUERIES)."""
    if isinstance(num_cars, bool) or not isinstance(num_cars, int | np.integer) or num_cars < 1:
        raise ValueError(f"num_cars (num_envs) must be an int >= 1, got {num_cars!r}")
    fused = _fused_queries(track, int(num_cars), queries)
    fused_step = None
    if fused is not None:
        from pia.env.fused_step import FusedStep

        if FusedStep.supports(dynamics):
            fused_step = FusedStep(dynamics, fused)
    rl = track.raceline
    s, xy = _frozen(rl.s_m), _frozen(rl.xy)
    d = np.roll(xy, -1, axis=0) - xy
    seg = np.arctan2(d[:, 1], d[:, 0])  # (M,) heading of segment i -> i+1
    turn = np.angle(np.exp(1j * (seg - np.roll(seg, 1))))
    heading = seg - 0.5 * turn  # (M,) at the nodes: exact tangent on a circle
    ds = float(np.median(np.diff(s)))
    vref = reference_speed(rl.curvature_1pm, ds, mu=1.0, mu_brake=0.8, v_max_mps=60.0)
    start = track.project(np.asarray(track.start_xy, float)[None], None)
    # Standing starts sit on the centreline at the start line, heading along it: a grid
    # slot (AC spawns cars on the grid), not the racing line, which can pass 1.4 m from
    # a wall there (the oval), where the first steering error is a crash.
    return EnvParams(
        track=track, dynamics=dynamics, num_cars=int(num_cars), cfg=cfg or EnvConfig(),
        car=car_of(dynamics), length_m=float(track.length_m),
        raceline=Raceline(s, xy, float(rl.length_m), _frozen(heading), _frozen(vref)),
        line_raceline_s_m=float(np.asarray(start.raceline_s_m)[0]),
        grid_xy=_frozen(track.start_xy), grid_yaw_rad=float(track.start_heading_rad),
        fused=fused, fused_step=fused_step,
    )  # fmt: skip


# -- state -----------------------------------------------------------------------------------
class EnvState(NamedTuple):
    """State of N cars (every array has leading axis N), a value: `reset` and `step` return
    new ones and never write to the one they are given."""

    key: np.ndarray  # (N, 2, RNG_WORDS) uint64 generator states (START_RNG, GRIP_RNG)
    dyn: np.ndarray  # (N, D) dynamics state
    held: np.ndarray  # (N, 3) [steer_wheel_deg, pedal, brake] in command units
    gear: np.ndarray  # (N,) float, 1..6
    steps: np.ndarray  # (N,) int, steps taken this episode
    s_m: np.ndarray  # (N,) centerline arclength (projection hint)
    su_m: np.ndarray  # (N,) unwrapped progress, m
    su_start_m: np.ndarray  # (N,)
    next_line_m: np.ndarray  # (N,)
    timing: np.ndarray  # (N,) bool
    lap_start_s: np.ndarray  # (N,)
    crossings: np.ndarray  # (N,) int, start-line crossings this episode
    session_laps: np.ndarray  # (N,) int, crossings this session (green rubbering; kept by reset)
    lap_count: np.ndarray  # (N,) int, timed laps completed
    lap_times_s: np.ndarray  # (N, MAX_LAPS) NaN-padded
    best_lap_s: np.ndarray  # (N,) NaN until a lap
    low_count: np.ndarray  # (N,) int
    low_armed: np.ndarray  # (N,) bool
    distance_m: np.ndarray  # (N,)
    ret: np.ndarray  # (N,) episodic return
    reason: np.ndarray  # (N,) int code into REASONS
    frame: np.ndarray  # (N, 25) current unscaled frame
    control_report: np.ndarray  # (N, 3) reported [steer_deg, throttle, brake]
    past_frames: np.ndarray  # (N, 3, 25)
    past_controls: np.ndarray  # (N, 3, 3)
    history: np.ndarray  # (N,) int, past steps available
    obs: np.ndarray  # (N, 125) current observation
    wheels_out: np.ndarray  # (N,) int, wheels outside the borders
    grip_scale: np.ndarray  # (N,) episode's grip scale (cfg.grip_scale_range), 1 = nominal
    raceline_s_m: np.ndarray  # (N,) racing-line arclength
    gap_m: np.ndarray  # (N,) ACGym gap, negative = left of the line
    tel: Telemetry | None = None  # telemetry of the current step; None before the first reset


_SESSION_FIELDS = ("key", "session_laps")
"""EnvState fields that `reset` keeps: the session's (the track's, the generators'), not
the episode's."""


def _fresh(params: EnvParams, key: np.ndarray, session_laps: np.ndarray) -> EnvState:
    """The state of cars before their first reset (tel None)."""
    n, z = params.num_cars, np.zeros(params.num_cars)
    return EnvState(
        key=key, dyn=np.zeros((n, params.dynamics.state_dim)),
        held=np.tile(act.INITIAL_HELD, (n, 1)), gear=np.ones(n),
        steps=np.zeros(n, dtype=np.int64),
        s_m=z.copy(), su_m=z.copy(), su_start_m=z.copy(), next_line_m=z.copy(),
        timing=np.zeros(n, dtype=bool), lap_start_s=z.copy(),
        crossings=np.zeros(n, dtype=np.int64), session_laps=session_laps,
        lap_count=np.zeros(n, dtype=np.int64),
        lap_times_s=np.full((n, MAX_LAPS), np.nan), best_lap_s=np.full(n, np.nan),
        low_count=np.zeros(n, dtype=np.int64), low_armed=np.zeros(n, dtype=bool),
        distance_m=z.copy(), ret=z.copy(), reason=np.zeros(n, dtype=np.int64),
        frame=np.zeros((n, ob.FRAME_DIM)), control_report=np.zeros((n, 3)),
        past_frames=np.zeros((n, ob.HISTORY_LEN, ob.FRAME_DIM)),
        past_controls=np.zeros((n, ob.HISTORY_LEN, 3)),
        history=np.zeros(n, dtype=np.int64), obs=np.zeros((n, ob.OBS_DIM)),
        wheels_out=np.zeros(n, dtype=np.int64), grip_scale=np.ones(n),
        raceline_s_m=z.copy(), gap_m=z.copy(),
    )  # fmt: skip


def _as_key(params: EnvParams, key) -> np.ndarray:
    """A (N, 2, RNG_WORDS) key from a key array, N seeds, one seed (N = 1) or None."""
    n = params.num_cars
    if key is None:
        return make_key([None] * n)
    if isinstance(key, np.ndarray) and key.ndim == 3:
        if key.shape != (n, 2, RNG_WORDS):
            raise ValueError(f"key must have shape {(n, 2, RNG_WORDS)}, got {key.shape}")
        return key.copy()
    seeds = [key] if isinstance(key, int | np.integer) and n == 1 else list(key)
    if len(seeds) != n:
        raise ValueError(f"need {n} seeds (one per car), got {len(seeds)}")
    return make_key(seeds)


def init(params: EnvParams, key=None) -> EnvState:
    """A new session before its first episode: generators from `key` (a make_key array, N
    seeds, one seed for N = 1, or None for fresh entropy), no laps driven; `reset` starts
    the cars (`step` before it raises ResetNeeded)."""
    return _fresh(params, _as_key(params, key), np.zeros(params.num_cars, dtype=np.int64))


def copy_state(state: EnvState) -> EnvState:
    """A deep copy of `state` (every array, the telemetry's too)."""
    tel = None
    if state.tel is not None:
        tel = Telemetry(**{k: np.array(v) for k, v in vars(state.tel).items()})
    return EnvState(*(np.array(v) for v in state[:-1]), tel=tel)


def reseed(params: EnvParams, state: EnvState, seeds) -> EnvState:
    """`state` with every car's generators seeded anew (`init`'s key argument); the next
    `reset` draws from them."""
    return state._replace(key=_as_key(params, seeds))


def restore_session(params: EnvParams, state: EnvState, laps_driven) -> EnvState:
    """`state` with the session's crossings (N,) (or a scalar for all cars) set, e.g. when
    a finetuning run resumes; ValueError for negative or non-integer counts."""
    value = np.broadcast_to(np.asarray(laps_driven), (params.num_cars,))
    if value.dtype.kind not in "iu" or (value < 0).any():
        raise ValueError(f"session laps must be integers >= 0, got {laps_driven!r}")
    return state._replace(session_laps=value.astype(np.int64))


# -- grip and starts -------------------------------------------------------------------------
def grip(params: EnvParams, state: EnvState) -> np.ndarray:
    """Grip multiplier (N,) passed to the dynamics: the surface's (Appendix B.2; green
    gains 1 % per `green_lap_gain` start-line crossings of the session, AC's LAP_GAIN, up
    to 1.00) times the episode's grip scale (1 unless cfg.grip_scale_range says other)."""
    cfg = params.cfg
    base = np.full(params.num_cars, cfg.base_grip)
    if cfg.surface == "green":
        gained = 0.01 * state.session_laps / cfg.green_lap_gain
        base = np.minimum(1.0, base + gained)
    return base * state.grip_scale


def raceline_pose(params: EnvParams, rl_s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (K, 2) and heading (K,) on the racing line, linear between 1 m nodes."""
    rl = params.raceline
    s = np.mod(rl_s_m, rl.length_m)
    x = np.interp(s, rl.s_m, rl.xy[:, 0], period=rl.length_m)
    y = np.interp(s, rl.s_m, rl.xy[:, 1], period=rl.length_m)
    m = len(rl.s_m)
    i = np.clip(np.searchsorted(rl.s_m, s, side="right") - 1, 0, m - 1)
    s_next = np.where(i + 1 < m, rl.s_m[(i + 1) % m], rl.length_m)
    f = (s - rl.s_m[i]) / (s_next - rl.s_m[i])
    h0, h1 = rl.heading_rad[i], rl.heading_rad[(i + 1) % m]
    return np.stack([x, y], axis=-1), h0 + f * np.angle(np.exp(1j * (h1 - h0)))


def reference_speed_at(params: EnvParams, rl_s_m: np.ndarray) -> np.ndarray:
    """Feasible speed (K,) at racing-line arclengths: the mu = 1.0 reference profile."""
    rl = params.raceline
    return np.interp(rl_s_m, rl.s_m, rl.vref_mps, period=rl.length_m)


def start_poses(
    params: EnvParams, key: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Start xy (K, 2), yaw (K,), speed (K,) of cars `idx` (cfg.start), on_line (K,) (True
    for cars placed on the start line: their lap 1 is timed from t = 0), and the key after
    the draws (a new array; 'line' and 'flying' draw nothing). At rest on the line means
    the grid slot (centreline); 'flying' starts on the racing line."""
    cfg = params.cfg
    k, mode = len(idx), cfg.start
    line_s = np.full(k, params.line_raceline_s_m)
    if mode in ("line", "flying"):
        rl_s, on_line = line_s, np.ones(k, dtype=bool)
        speed = reference_speed_at(params, rl_s) if mode == "flying" else np.zeros(k)
    else:
        key = key.copy()
        n_u = 3 if mode == "mixed" else 2  # 'random' draws exactly what it always drew
        u = np.array([_draw(key, i, START_RNG, n_u) for i in idx]).reshape(k, n_u)  # (K, n_u)
        rl_s = u[:, 0] * params.raceline.length_m
        lo, hi = cfg.random_start_speed_frac
        speed = (lo + (hi - lo) * u[:, 1]) * reference_speed_at(params, rl_s)
        on_line = u[:, 2] < cfg.mixed_line_prob if mode == "mixed" else np.zeros(k, bool)
        rl_s, speed = np.where(on_line, line_s, rl_s), np.where(on_line, 0.0, speed)
    xy, yaw = raceline_pose(params, rl_s)
    if mode != "flying":  # at rest on the line: the grid slot, not the racing line
        xy = np.where(on_line[:, None], params.grid_xy[None], xy)
        yaw = np.where(on_line, params.grid_yaw_rad, yaw)
    return xy, yaw, speed, on_line, key


def draw_grip_scale(
    params: EnvParams, key: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Grip scales (K,) of cars `idx` starting an episode, uniform in cfg.grip_scale_range
    from each car's grip generator, and the key after the draws; lo = hi draws nothing."""
    lo, hi = params.cfg.grip_scale_range
    if lo == hi:
        return np.full(len(idx), lo), key
    key = key.copy()
    return lo + (hi - lo) * np.array([_draw(key, i, GRIP_RNG, None) for i in idx]), key


def car_start_gear(params: EnvParams, speed_mps: np.ndarray) -> np.ndarray:
    """The gear a car starts in at `speed_mps` (gearbox.start_gear of params.car), float."""
    return start_gear(params.car, speed_mps).astype(float)


# -- reset and step --------------------------------------------------------------------------
class _Draft:
    """The fields of an EnvState as attributes, the ones listed copied: what one call writes
    to, so the state it was made from stays as it was. `done()` is the new EnvState."""

    def __init__(self, state: EnvState, copied: Sequence[str], owned: Sequence[str] = ()):
        self.__dict__.update(state._asdict())
        for name in copied:
            self.__dict__[name] = self.__dict__[name].copy()
        self._owned = {*copied, *owned}  # fields this draft may write in place

    def own(self, name: str) -> np.ndarray:
        """Field `name` as this draft's own copy (copied on the first write)."""
        if name not in self._owned:
            self.__dict__[name] = self.__dict__[name].copy()
            self._owned.add(name)
        return self.__dict__[name]

    def put(self, name: str, idx: np.ndarray | slice, value: np.ndarray) -> None:
        """Rows `idx` of field `name` := `value`, an array this call computed: taken as the
        field itself when it is every row (slice) of the same dtype and shape, else
        written into the draft's own copy (the same numbers, one copy fewer)."""
        old = self.__dict__[name]
        if (
            isinstance(idx, slice)
            and name not in self._owned
            and value.shape == old.shape
            and value.dtype == old.dtype
        ):
            self.__dict__[name] = value
            self._owned.add(name)
        else:
            self.own(name)[idx] = value

    def done(self) -> EnvState:
        return EnvState(**{f: self.__dict__[f] for f in EnvState._fields})


_ARRAY_FIELDS = EnvState._fields[:-1]
_EPISODE_FIELDS = tuple(f for f in _ARRAY_FIELDS if f not in _SESSION_FIELDS)
"""The fields `reset` starts afresh."""
_LAP_TABLE = ("lap_count", "lap_times_s", "best_lap_s")
"""Written by a step only when a lap ends (copied then)."""
_PUT_BY_STEP = ("past_frames", "past_controls", "frame", "control_report", "obs")
"""Written by a step with whole new rows (`_Draft.put`)."""
_STEP_WRITES = tuple(
    f
    for f in _ARRAY_FIELDS
    if f not in ("key", "su_start_m", "grip_scale", *_LAP_TABLE, *_PUT_BY_STEP)
)
"""Fields a step updates in place: copied before it does."""


def reset(
    params: EnvParams, state: EnvState | Any = None, cars: Sequence[int] | np.ndarray | None = None
) -> tuple[EnvState, np.ndarray, dict[str, np.ndarray]]:
    """Start an episode for cars `cars` (default all); returns (state, obs (N, 125), info).

    `state`: an EnvState (the next episode of its session: its generators continue and its
    session laps are kept; cars not in `cars` keep their state), or anything `init` takes
    as a key (a new session: N seeds, one seed for N = 1, a make_key array, or None).
    A partial reset needs a state whose cars have been reset once (RuntimeError)."""
    if not isinstance(state, EnvState):
        state = init(params, state)
    n = params.num_cars
    idx = np.arange(n) if cars is None else np.asarray(cars, dtype=np.int64)
    if state.tel is None and np.arange(n)[idx].shape[0] != n:
        raise RuntimeError("reset all cars before a partial reset")
    fresh = _fresh(params, state.key, state.session_laps)
    if cars is None:  # every row fresh: start from the fresh arrays themselves
        st = _Draft(fresh._replace(tel=state.tel), (), owned=_EPISODE_FIELDS)
    else:
        st = _Draft(state, _EPISODE_FIELDS)
        for name in _EPISODE_FIELDS:
            getattr(st, name)[idx] = getattr(fresh, name)[idx]
    xy, yaw, speed, on_line, key = start_poses(params, state.key, idx)
    st.grip_scale[idx], st.key = draw_grip_scale(params, key, idx)
    dynamics, length = params.dynamics, params.length_m
    st.dyn[idx] = bucketed(dynamics.initial_state, (xy[:, 0], xy[:, 1], yaw, speed))
    st.gear[idx] = car_start_gear(params, speed)
    proj = bucketed(params.track.project, (xy, None))
    s0 = np.asarray(proj.s_m, float)
    # on the line, lap 1 is timed from t = 0; elsewhere (out-lap) the first crossing
    # starts the clock
    su = np.where(on_line, laps.wrap_delta(s0, length), s0)
    st.next_line_m[idx] = length
    st.timing[idx] = on_line
    st.s_m[idx], st.su_m[idx], st.su_start_m[idx] = s0, su, su
    _observe(params, st, idx, first=True)
    new = st.done()
    return new, new.obs, info(params, new)


def step(
    params: EnvParams, state: EnvState, action: np.ndarray
) -> tuple[EnvState, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Advance all live cars by one control period; returns (state, obs (N, 125), reward
    (N,), terminated (N,), truncated (N,), info). Cars already done stay frozen (reward 0,
    flags False) until `reset`; before the first reset: ResetNeeded."""
    if state.tel is None:
        raise ResetNeeded("Cannot call step() before calling reset()")
    n, cfg, dt = params.num_cars, params.cfg, params.dt_s
    a = act.validate(action, n)
    live = state.reason == 0
    if not live.any():  # every car waits for its reset
        none = np.zeros(n, dtype=bool)
        return state, state.obs, np.zeros(n), none, none.copy(), info(params, state)
    idx = slice(None) if live.all() else np.flatnonzero(live)  # slices avoid copies
    rows = np.arange(n)[idx]
    st = _Draft(state, _STEP_WRITES)
    # 1. actions -> held command -> dynamics control (pia.env.actions)
    st.held[idx] = act.integrate(st.held[idx], a[idx], cfg.actions)
    control = act.to_control(st.held[idx], st.gear[idx])  # (K, 4)
    g = grip(params, st)[idx]
    # 2. one 40 ms dynamics step (the fast layer: with the telemetry and track queries)
    fused = _fused_period(params, st, idx, control, g)
    if fused is None:
        st.dyn[idx] = bucketed(params.dynamics.step, (st.dyn[idx], control, g))
    st.steps[idx] += 1
    # push the previous frame into the history before observing the new one (oldest out)
    for past, last in (("past_frames", "frame"), ("past_controls", "control_report")):
        shifted = getattr(state, past)[idx, 1:], getattr(state, last)[idx][:, None]
        st.put(past, idx, np.concatenate(shifted, axis=1))
    st.history[idx] += 1
    prev_xy = np.stack([st.tel.x_m[idx], st.tel.y_m[idx]], axis=-1)
    t_prev = (st.steps[idx] - 1) * dt
    su_prev = st.su_m[idx].copy()  # idx may be a slice: a view
    # 3.-4. telemetry, gearbox, geometry, observation; the reward
    r = np.zeros(n)
    r[idx] = _observe(params, st, idx, first=False, control=control, grip_k=g, fused=fused)
    # 5. laps (progress-based, laps.py)
    crossed, lap_time, nl, timing, lap_start = laps.lap_crossings(
        su_prev, st.su_m[idx], st.next_line_m[idx], st.timing[idx], st.lap_start_s[idx],
        t_prev, dt, params.length_m,
    )  # fmt: skip
    st.next_line_m[idx], st.timing[idx], st.lap_start_s[idx] = nl, timing, lap_start
    st.crossings[idx] += crossed
    st.session_laps[idx] += crossed
    done_lap = ~np.isnan(lap_time)
    for j in np.flatnonzero(done_lap):  # a lap ends every few hundred steps: cheap
        i = rows[j]
        count, times, best = (st.own(f) for f in _LAP_TABLE)
        if count[i] < MAX_LAPS:
            times[i, count[i]] = lap_time[j]
        best[i] = np.fmin(best[i], lap_time[j])
        count[i] += 1
    tel = st.tel
    xy = np.stack([tel.x_m[idx], tel.y_m[idx]], axis=-1)
    st.distance_m[idx] += np.hypot(*(xy - prev_xy).T)
    st.ret[idx] += r[idx]
    # 6. termination (Appendix B.3): crash, low speed; truncation: time limit
    st.low_count[idx], st.low_armed[idx] = laps.low_speed_counter(
        st.low_count[idx], st.low_armed[idx], tel.speed_mps[idx], st.steps[idx],
        cfg.low_speed_mps, params.grace_steps,
    )  # fmt: skip
    crash = st.wheels_out[idx] >= cfg.wheels_out_limit
    slow = st.low_count[idx] > params.low_steps
    limit = st.steps[idx] >= cfg.max_episode_steps
    code = np.where(crash, 1, np.where(slow, 2, np.where(limit, 3, 0)))  # first rule wins
    st.reason[idx] = code
    terminated = np.zeros(n, dtype=bool)
    truncated = np.zeros(n, dtype=bool)
    terminated[idx] = (code == 1) | (code == 2)
    truncated[idx] = code == 3
    new = st.done()
    return new, new.obs, r, terminated, truncated, info(params, new)


def _fused_period(params: EnvParams, st: _Draft, idx, control: np.ndarray, g: np.ndarray):
    """The fused step of cars `idx` (params.fused_step), writing their new dynamics state
    into `st`: (telemetry, queries) for `_observe`; None without a fused step. A state that
    is not finite is recomputed by the dynamics itself, which names what is wrong."""
    if params.fused_step is None:
        return None
    dyn, tel, q = params.fused_step(st.dyn[idx], control, g, st.s_m[idx], params.wheel_body_m)
    if not np.isfinite(dyn).all():
        st.dyn[idx] = bucketed(params.dynamics.step, (st.dyn[idx], control, g))
        return None
    st.dyn[idx] = dyn
    return tel, q


def _observe(
    params: EnvParams,
    st: _Draft,
    idx: np.ndarray | slice,
    first: bool,
    control: np.ndarray | None = None,
    grip_k: np.ndarray | None = None,
    fused: tuple | None = None,
) -> np.ndarray:
    """Telemetry + geometry + observation of cars `idx`, written into the draft `st`
    (`fused`: telemetry and queries the fused step computed); returns their reward (K,)."""
    cfg, track = params.cfg, params.track
    if control is None:
        control = act.to_control(st.held[idx], st.gear[idx])
    if grip_k is None:
        grip_k = grip(params, st)[idx]
    if fused is not None:
        tel, q = fused
    else:
        tel, q = bucketed(params.dynamics.telemetry, (st.dyn[idx], control, grip_k)), None
    st.tel = _with_telemetry(st.tel, idx, tel, params.num_cars)
    car = params.car
    if q is None and params.fused is not None and not first:  # fast: one call
        q = params.fused(tel.x_m, tel.y_m, tel.yaw_rad, st.s_m[idx], params.wheel_body_m)
    if q is not None:
        s_new, center_offset, rl_s, rl_offset = q.s_m, q.center_offset_m, q.raceline_s_m, \
            q.raceline_offset_m  # fmt: skip
        rays, curv, out = q.rays_m, q.curvature_1pm, q.wheels_out
    else:  # the spec: the track's queries one by one
        xy = np.stack([tel.x_m, tel.y_m], axis=-1)  # (K, 2)
        proj = bucketed(track.project, (xy, None if first else st.s_m[idx]))
        s_new, center_offset = np.asarray(proj.s_m, float), np.asarray(proj.center_offset_m, float)
        rl_s, rl_offset = np.asarray(proj.raceline_s_m, float), proj.raceline_offset_m
        rays = bucketed(_rays, (xy, tel.yaw_rad, s_new), track)  # (K, 11)
        curv = bucketed(track.raceline_curvature_ahead, (rl_s,), ob.CURVATURE_AHEAD_M)  # (K, 12)
        wheels = wheel_positions(tel.x_m, tel.y_m, tel.yaw_rad, car.lf_m, car.lr_m,
                                 cfg.track_width_m)  # fmt: skip
        out = _wheels_out(track, wheels, s_new, center_offset)
    if not first:
        st.su_m[idx] += laps.wrap_delta(s_new - st.s_m[idx], params.length_m)
    st.s_m[idx] = s_new
    gap = -np.asarray(rl_offset, float)  # ACGym: negative on the left
    st.wheels_out[idx], st.raceline_s_m[idx], st.gap_m[idx] = out, rl_s, gap
    st.put("frame", idx, ob.frame_values(
        tel.speed_mps, gap, tel.force_feedback, tel.rpm, tel.ay_g, tel.ax_g, tel.gear,
        tel.yaw_rate_radps, tel.vx_mps, tel.vy_mps, tel.slip_angle_deg, rays,
    ))  # fmt: skip
    reported = np.stack([tel.steer_wheel_deg, control[:, 1], control[:, 2]], -1)
    st.put("control_report", idx, reported)
    st.put("obs", idx, ob.assemble(
        st.frame[idx], out >= cfg.wheels_out_limit, curv, st.control_report[idx],
        st.past_controls[idx], st.past_frames[idx], st.history[idx],
    ))  # fmt: skip
    if not first:  # automatic gearbox for the next step (pia.dynamics.gearbox)
        st.gear[idx] = shift(st.gear[idx], tel.rpm, throttle=control[:, 1])
    return reward(tel.speed_mps, gap, cfg.reward_alpha_per_m)


def _wheels_out(track, wheels: np.ndarray, s_m: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """Wheels outside the borders (K,) for wheel positions (K, 4, 2).

    Only cars whose centre is within WHEEL_TEST_MARGIN_M of a border are tested with
    `track.contains`: a wheel is at most hypot(l_f, tw/2) = 1.83 m from the CoG and the
    signed distance to the centerline changes by at most the distance moved, so a car
    further inside has all four wheels on the track (same answer, 4 projections fewer).
    """
    widths_at = getattr(track, "widths_at", None)
    if widths_at is None:
        return (~bucketed(track.contains, (wheels, s_m))).sum(axis=1)
    wl, wr = widths_at(s_m)
    near = (offset_m > wl - WHEEL_TEST_MARGIN_M) | (offset_m < -wr + WHEEL_TEST_MARGIN_M)
    out = np.zeros(len(s_m), dtype=np.int64)
    if near.any():
        inside = bucketed(track.contains, (wheels[near], s_m[near]))
        out[near] = (~inside).sum(axis=1)
    return out


def _rays(xy: np.ndarray, yaw_rad: np.ndarray, s_m: np.ndarray, track) -> np.ndarray:
    """ACGym's 11 border rays; the car's own s as the hint keeps them on its branch of
    the track (Suzuka's crossing) and saves a second projection."""
    return track.ray_distances(xy, yaw_rad, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M, s_hint_m=s_m)


def _with_telemetry(
    old: Telemetry | None, idx: np.ndarray | slice, tel: Telemetry, n: int
) -> Telemetry:
    """The latest telemetry of all n cars: `old` (None: zeros) with rows `idx` from `tel`,
    as new float64 arrays (copies: a dynamics may hand out buffers it reuses)."""
    if isinstance(idx, slice) and idx == slice(None):
        return Telemetry(**{k: np.array(v, dtype=float) for k, v in vars(tel).items()})
    rows = {}
    for k, v in vars(tel).items():
        v = np.asarray(v)
        rows[k] = np.zeros((n, *v.shape[1:])) if old is None else getattr(old, k).copy()
        rows[k][idx] = v
    return Telemetry(**rows)


# -- info ------------------------------------------------------------------------------------
def info(params: EnvParams, state: EnvState) -> dict[str, np.ndarray]:
    """The episode info of every car as arrays (N,) (lap_times_s (N, MAX_LAPS) NaN-padded):
    what `car_info` and the vector env's infos read. Some entries are the state's own arrays:
    copy them before writing."""
    length = params.length_m
    return {
        "reason": _REASON_NAMES[state.reason],
        "lap_count": state.lap_count,
        "lap_times_s": state.lap_times_s,
        "best_lap_s": state.best_lap_s,
        "distance_m": state.distance_m,
        "progress_m": state.su_m - state.su_start_m,
        "lap_progress": np.mod(state.s_m, length) / length,
        "episode_return": state.ret,
        "episode_steps": state.steps,
        "wheels_out": state.wheels_out,
        "grip": grip(params, state),
        "session_laps": state.session_laps,
    }


def car_info(infos: dict[str, np.ndarray], i: int) -> dict:
    """The info of car i from `info` arrays, as the single env gives it (Python scalars and
    lists, JSON-ready; what metrics.episode_metrics reads)."""
    n_laps = int(infos["lap_count"][i])
    times = infos["lap_times_s"][i, : min(n_laps, MAX_LAPS)]
    return {
        "reason": str(infos["reason"][i]),
        "lap_count": n_laps,
        "lap_times_s": [float(t) for t in times],
        "last_lap_s": float(times[-1]) if n_laps else None,  # None (JSON null): no lap
        "best_lap_s": float(infos["best_lap_s"][i]) if n_laps else None,
        "distance_m": float(infos["distance_m"][i]),
        "progress_m": float(infos["progress_m"][i]),
        "lap_progress": float(infos["lap_progress"][i]),
        "episode_return": float(infos["episode_return"][i]),
        "episode_steps": int(infos["episode_steps"][i]),
        "wheels_out": int(infos["wheels_out"][i]),
        "grip": float(infos["grip"][i]),
        "session_laps": int(infos["session_laps"][i]),
    }


# -- the mutable wrapper ---------------------------------------------------------------------
class RacingCore:
    """N cars on `track` driven by `dynamics` (pia.dynamics.protocol.Dynamics): holds the
    frozen `params` and the current `state` and calls the pure functions above.

    `state` is an EnvState from the start (`init`: tel None until the first `reset`);
    `last_info` is the info arrays of the last reset or step."""

    def __init__(self, track, dynamics: Dynamics, num_cars: int, cfg: EnvConfig | None = None,
                 queries: str = "auto"):  # fmt: skip
        self.params = make_params(track, dynamics, num_cars, cfg, queries)
        self.state = init(self.params)
        self.last_info = info(self.params, self.state)

    # read-only views of the params
    track = property(lambda self: self.params.track)
    dynamics = property(lambda self: self.params.dynamics)
    cfg = property(lambda self: self.params.cfg, doc="The EnvConfig (params.cfg).")
    car = property(lambda self: self.params.car, doc="The CarParams (params.car).")
    length_m = property(lambda self: self.params.length_m)
    dt_s = property(lambda self: self.params.dt_s)
    num_cars = property(lambda self: self.params.num_cars, doc="N, the batch size (also `n`).")
    n = num_cars

    @property
    def rngs(self) -> list[np.random.Generator]:
        """Each car's start generator (copies at the key's state: drawing from them leaves
        the core as it is)."""
        return [generator(w) for w in self.state.key[:, START_RNG]]

    @property
    def grip_rngs(self) -> list[np.random.Generator]:
        """Each car's grip generator (copies, as `rngs`)."""
        return [generator(w) for w in self.state.key[:, GRIP_RNG]]

    def seed(self, seeds: Sequence[int | None]) -> None:
        """One generator per car (car i of a vector env seeded like a single env), and one
        for its grip scale from the same seed (GRIP_STREAM)."""
        self.state = reseed(self.params, self.state, seeds)

    def reset(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Reset cars `idx` (default all) to a start state; returns observations (N, 125)."""
        self.state, obs, self.last_info = reset(self.params, self.state, idx)
        return obs

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance all live cars; returns obs (N, 125), reward (N,), terminated (N,),
        truncated (N,). Cars already done must be reset first (they would stay frozen)."""
        self.state, obs, r, term, trunc, self.last_info = step(self.params, self.state, action)
        return obs, r, term, trunc

    def start_poses(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Start xy, yaw, speed and on_line of cars `idx` (`start_poses`), drawn from (and
        advancing) their generators."""
        xy, yaw, speed, on_line, key = start_poses(self.params, self.state.key, idx)
        self.state = self.state._replace(key=key)
        return xy, yaw, speed, on_line

    def start_gear(self, speed_mps: np.ndarray) -> np.ndarray:
        """The gear a car starts in at `speed_mps` (gearbox.start_gear), as a float column."""
        return car_start_gear(self.params, speed_mps)

    def grip(self) -> np.ndarray:
        """Grip multiplier (N,) passed to the dynamics (`grip`)."""
        return grip(self.params, self.state)

    def grip_scale(self) -> np.ndarray:
        """The episode's grip scale of each car (N,), a copy: what a dataset records per
        episode (cfg.grip_scale_range); 1 for the nominal car."""
        return self.state.grip_scale.copy()

    def session_laps(self) -> np.ndarray:
        """Start-line crossings of each car's session (N,) int: the green surface's rubber,
        which outlives episode resets (in Assetto Corsa the dynamic track belongs to the
        server session, not to the car). A copy; `restore_session` sets it."""
        return self.state.session_laps.copy()

    def restore_session(self, laps_driven) -> None:
        """Set the session's crossings (N,) (or a scalar for all cars) (`restore_session`)."""
        self.state = restore_session(self.params, self.state, laps_driven)

    def info(self, i: int) -> dict:
        """The episode info of car i (what metrics.episode_metrics reads)."""
        return car_info(info(self.params, self.state), i)

    def batch_info(self) -> dict[str, np.ndarray]:
        """The same as `info`, as arrays over all cars (copies: vector env infos)."""
        return {k: np.array(v) for k, v in info(self.params, self.state).items()}
