"""`RacingEnv`: the single-car gymnasium environment, a thin wrapper of the pure core
(pia.env.core: `reset` / `step` over frozen `EnvParams` and an `EnvState`) with N = 1.

The env holds a `RacingCore` (`env.core`: the params and the current state) and converts
between gymnasium's API and the core's: the action (3,) -> (1, 3), the observation
(1, 125) float64 -> (125,) float32, the info arrays -> a dict of Python scalars.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from pia.dynamics.protocol import Dynamics
from pia.dynamics.registry import make_dynamics
from pia.env import actions as act
from pia.env.config import EnvConfig
from pia.env.core import RacingCore, ResetNeeded, car_info
from pia.env.observation import OBS_DIM

DEFAULT_TRACK = "oval"
"""Built-in analytic track used when none is given (pia.track.builtin_track_names())."""


def observation_space() -> gymnasium.spaces.Box:
    """Unbounded, as ACGym's: rays can reach 200 m and the gap is not clipped."""
    return gymnasium.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)


def action_space() -> gymnasium.spaces.Box:
    """[steer, throttle, brake], each in [-1, 1] (Appendix B.3)."""
    return gymnasium.spaces.Box(-1.0, 1.0, (act.ACT_DIM,), np.float32)


def make_config(config: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """An EnvConfig from a base config and keyword overrides (None values are ignored)."""
    if config is not None and not isinstance(config, EnvConfig):
        raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
    base = config or EnvConfig()
    fields = {k: v for k, v in overrides.items() if v is not None}
    unknown = sorted(set(fields) - set(EnvConfig.__dataclass_fields__))
    if unknown:
        raise TypeError(
            f"unknown environment option(s) {unknown}; EnvConfig fields are "
            f"{sorted(EnvConfig.__dataclass_fields__)}"
        )
    return EnvConfig(**{**base.__dict__, **fields})


TRACK_ATTRIBUTES = ("length_m", "raceline", "start_xy", "project", "ray_distances", "contains")
"""What the core uses of a track object (pia.track.Track has them all)."""
DYNAMICS_ATTRIBUTES = ("state_dim", "initial_state", "step", "telemetry")
"""What the core uses of a dynamics object (pia.dynamics.protocol.Dynamics)."""


def time_limit_steps(env: gymnasium.Env) -> int | None:
    """max_episode_steps of the gymnasium TimeLimit wrapping `env` in the current call, else
    None.

    gymnasium >= 1.0's make(max_episode_steps=N) passes N only to its TimeLimit wrapper
    (not the env, nor `env.unwrapped.spec`: Gymnasium issue #871), so the env cannot name
    the truncation. A wrapper's reset calls the env's reset, so the wrapper is `self` in a
    frame up the stack: found there, the env truncates at the same step itself, with
    reason 'time_limit' (also under SyncVectorEnv, and for a TimeLimit applied by hand)."""
    frame = sys._getframe(1)
    for _ in range(32):  # gymnasium stacks a handful of wrappers; stop well before deep stacks
        if frame is None:
            return None
        obj = frame.f_locals.get("self")
        if isinstance(obj, gymnasium.wrappers.TimeLimit) and obj.unwrapped is env:
            return int(obj._max_episode_steps)
        frame = frame.f_back
    return None


def make_core(
    num_cars: int,
    track: Any = DEFAULT_TRACK,
    dynamics: str | Dynamics = "ode",
    tracks_dir: str | Path | None = None,
    config: EnvConfig | None = None,
    queries: str = "auto",
    **overrides: Any,
) -> RacingCore:
    """The batched core from the env's constructor arguments: `track` is a pia.track.Track
    or a name for pia.track.load_track; `dynamics` a registry name or a Dynamics object
    (the env's car is the dynamics' own `params`, pia.env.core.car_of); `queries` how a step
    asks the track (pia.env.core.QUERIES: the fused fast layer or the spec)."""
    from pia.track import load_track

    cfg = make_config(config, **overrides)
    track_obj = load_track(track, tracks_dir=tracks_dir) if isinstance(track, str | Path) else track
    missing = [a for a in TRACK_ATTRIBUTES if not hasattr(track_obj, a)]
    if missing:
        raise TypeError(
            f"track must be a name, a CSV path or a pia.track.Track, got "
            f"{type(track).__name__} (lacks {missing})"
        )
    dyn = make_dynamics(dynamics) if isinstance(dynamics, str) else dynamics
    missing = [a for a in DYNAMICS_ATTRIBUTES if not hasattr(dyn, a)]
    if missing:
        raise TypeError(
            f"dynamics must be a registry name or a Dynamics object, got "
            f"{type(dynamics).__name__} (lacks {missing})"
        )
    return RacingCore(track_obj, dyn, num_cars, cfg, queries)


class RacingEnv(gymnasium.Env):
    """Autonomous racing with ACGym's observation, action and reward interface (Appendix
    B.3), on a pluggable dynamics model (ODE, simplified ODE, target simulator).

    Observation (125,), float32, unbounded: pia.env.observation.LAYOUT, value / scale.

    | idx    | channel                                  | unit     | scale |
    |--------|------------------------------------------|----------|-------|
    | 0      | speed                                    | m/s      | 80    |
    | 1      | gap to the racing line (neg. = left)     | m        | 10    |
    | 2      | force-feedback proxy F_yf / capacity     | -        | 1     |
    | 3      | engine rpm                               | rpm      | 10000 |
    | 4, 5   | lateral, longitudinal acceleration       | g        | 5     |
    | 6      | gear, AC counting (2 = 1st)              | -        | 8     |
    | 7      | yaw rate                                 | rad/s    | pi    |
    | 8, 9   | body vx (forward), vy (left)             | m/s      | 80,20 |
    | 10-13  | slip angles fl, fr, rl, rr               | deg      | 25    |
    | 14-24  | 11 rays -90..+90 deg (right..left)       | m        | 200   |
    | 25     | 3+ wheels outside the borders            | 0/1      | 1     |
    | 26-37  | racing-line curvature +0..+275 m         | 1/m      | 0.1   |
    | 38-46  | reported steer, throttle, brake t-3..t-1 | deg,-,-  | 450,1,1 |
    | 47-49  | reported steer, throttle, brake at t     | deg,-,-  | 450,1,1 |
    | 50-124 | channels 0-24 at t-3, t-2, t-1 (0 until 3 steps exist) | | |

    Action (3,) in [-1, 1]: [steer, throttle, brake] as deltas on a held command starting at
    [0, -1, -1]: 36 deg of steering-wheel angle per step up to the 240 deg lock, pedals 0.48
    per step in [-1, 1] mapped to [0, 1]. Finite values outside [-1, 1] are clipped; NaN/inf
    raise ValueError. `relative_actions=False` takes the action as the absolute command.

    Reward: r = v_kmh (1 - alpha |gap|) / 300, alpha = 1/12 per m (ACGym), unclipped.

    Start: on the racing line at the start line, at rest (`start="line"`) or at the
    reference speed (`start="flying"`), or at a seeded random point on the racing line at a
    feasible speed (`start="random"`).

    Termination: 3+ wheels outside the borders ('crash'); speed < 5 km/h for > 2 s once the
    clock is armed ('low_speed'; `low_speed_rule="acgym"`: 1 m/s for 10 s). Truncation at
    `max_episode_steps` (15,000 = 600 s at 25 Hz; 'time_limit').

    info: reason, lap_count, lap_times_s (interpolated at the line), last_lap_s, best_lap_s,
    distance_m, progress_m, lap_progress, episode_return, episode_steps, wheels_out, grip,
    plus `extra_info` (ids the pipeline passes through).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        track: Any = DEFAULT_TRACK,
        dynamics: str | Dynamics = "ode",
        surface: str | None = None,
        tracks_dir: str | Path | None = None,
        max_episode_steps: int | None = None,
        start: str | None = None,
        relative_actions: bool = True,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        extra_info: Mapping[str, Any] | None = None,
        queries: str = "auto",
        **overrides: Any,
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: choose None or 'rgb_array'")
        cfg = make_config(
            config, surface=surface, max_episode_steps=max_episode_steps, start=start, **overrides
        )
        if not relative_actions:
            cfg = make_config(cfg, actions=dataclasses.replace(cfg.actions, relative=False))
        self.core = make_core(1, track, dynamics, tracks_dir, cfg, queries)
        self.render_mode = render_mode
        if extra_info is not None and not isinstance(extra_info, Mapping):
            raise TypeError(f"extra_info must be a mapping, got {type(extra_info).__name__}")
        self.extra_info = dict(extra_info or {})
        self.observation_space = observation_space()
        self.action_space = action_space()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed([seed])
        limit = time_limit_steps(self) or getattr(self.spec, "max_episode_steps", None)
        if limit is not None and limit != self.core.cfg.max_episode_steps:
            # gymnasium.make(max_episode_steps=...) (or a TimeLimit wrapper) sets the episode
            # length, and gymnasium tells only its wrapper, which the env meets first here:
            # the env runs params with that limit from now on (new frozen params, the track
            # tables shared), so the core truncates at the same step and says 'time_limit'.
            self.core.params = self.core.params.with_config(max_episode_steps=limit)
        obs = self.core.reset()
        return obs[0].astype(np.float32), self._info()

    def step(self, action):
        state = self.core.state
        if state.tel is None:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        if state.reason[0] != 0:
            raise ResetNeeded("the episode has ended: call env.reset() before env.step()")
        a = act.as_array(action)
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) [steer, throttle, brake], got {a.shape}")
        obs, r, term, trunc = self.core.step(a[None])  # the core checks finite, clips
        return obs[0].astype(np.float32), float(r[0]), bool(term[0]), bool(trunc[0]), self._info()

    def _info(self) -> dict:
        """Car 0's info from the last reset or step (pia.env.core.car_info) + extra_info."""
        return {**car_info(self.core.last_info, 0), **self.extra_info}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.core.state.tel is None:
            raise ResetNeeded("Cannot call env.render() before calling env.reset()")
        from pia.env.render import render_topdown

        return render_topdown(self.core, car=0)
