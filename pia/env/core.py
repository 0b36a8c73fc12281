"""The batched racing core: N cars on one track, in NumPy (ARCHITECTURE.md: the single env
is this core with N = 1, so the vector env equals N single envs by construction).

One `step` = actions -> held control (delta integration) -> dynamics step (25 Hz) ->
automatic gearbox -> geometry (projection, rays, curvature, wheels) -> reward, laps,
termination -> the 125-channel observation. Cars that are done stay frozen until reset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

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

_SESSION_FIELDS = ("session_laps",)
"""CarState fields that `reset` keeps: the session's (the track's), not the episode's."""
GRIP_STREAM = 0x67726970
"""Second word of each car's grip-generator seed [seed, GRIP_STREAM] ('grip' in ASCII): the
grip scale has a stream of its own, so drawing it leaves the car's start poses (and all
else its generator draws) as they are without the grip family."""


class ResetNeeded(gymnasium.error.ResetNeeded, RuntimeError):
    """step() (or render()) called before reset(), or after the episode ended (gymnasium's
    ResetNeeded; also a RuntimeError, which the single env raised before)."""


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


def wheel_positions(
    x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, lf_m: float, lr_m: float, tw_m: float
) -> np.ndarray:
    """World positions (N, 4, 2) of the fl, fr, rl, rr wheel centres: axles at +lf and -lr
    from the CoG (Table 3), wheels at +-tw/2 (left positive)."""
    bx = np.array([lf_m, lf_m, -lr_m, -lr_m])
    by = np.array([0.5, -0.5, 0.5, -0.5]) * tw_m
    c, s = np.cos(yaw_rad)[:, None], np.sin(yaw_rad)[:, None]
    return np.stack([x_m[:, None] + c * bx - s * by, y_m[:, None] + s * bx + c * by], axis=-1)


def reward(speed_mps: np.ndarray, gap_m: np.ndarray, alpha_per_m: float) -> np.ndarray:
    """r = v_kmh (1 - alpha |d|) / 300 (ACGym get_reward; Appendix B.3), unclipped (N,)."""
    return 3.6 * speed_mps * (1.0 - alpha_per_m * np.abs(gap_m)) / 300.0


@dataclass
class CarState:
    """Dynamic state of N cars (all arrays have leading axis N); mutated by `RacingCore`."""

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
    tel: Telemetry | None = None  # telemetry of the current step


class RacingCore:
    """N cars on `track` driven by `dynamics` (pia.dynamics.protocol.Dynamics)."""

    def __init__(
        self,
        track,
        dynamics: Dynamics,
        num_cars: int,
        cfg: EnvConfig | None = None,
        params: CarParams = F3,
    ):
        if isinstance(num_cars, bool) or not isinstance(num_cars, int | np.integer) or num_cars < 1:
            raise ValueError(f"num_cars (num_envs) must be an int >= 1, got {num_cars!r}")
        cfg = cfg or EnvConfig()
        self.track, self.dynamics, self.n, self.cfg, self.params = (
            track, dynamics, num_cars, cfg, params,
        )  # fmt: skip
        self.dt_s = CONTROL_DT_S
        self.length_m = float(track.length_m)
        rl = track.raceline
        self._rl_s = np.asarray(rl.s_m, dtype=np.float64)  # (M,)
        self._rl_xy = np.asarray(rl.xy, dtype=np.float64)  # (M, 2)
        self._rl_len = float(rl.length_m)
        d = np.roll(self._rl_xy, -1, axis=0) - self._rl_xy
        seg = np.arctan2(d[:, 1], d[:, 0])  # (M,) heading of segment i -> i+1
        turn = np.angle(np.exp(1j * (seg - np.roll(seg, 1))))
        self._rl_heading = seg - 0.5 * turn  # (M,) at the nodes: exact tangent on a circle
        ds = float(np.median(np.diff(self._rl_s)))
        self._rl_vref = reference_speed(rl.curvature_1pm, ds, mu=1.0, mu_brake=0.8, v_max_mps=60.0)
        start = track.project(np.asarray(track.start_xy, float)[None], None)
        self._line_rl_s = float(np.asarray(start.raceline_s_m)[0])  # racing-line s at the line
        # Standing starts sit on the centreline at the start line, heading along it: a grid
        # slot (AC spawns cars on the grid), not the racing line, which can pass 1.4 m from
        # a wall there (the oval), where the first steering error is a crash.
        self._grid_xy = np.asarray(track.start_xy, dtype=np.float64)  # (2,)
        self._grid_yaw = float(track.start_heading_rad)
        self._low_steps = int(round(cfg.low_speed_s / self.dt_s))
        self._grace_steps = int(round(cfg.low_speed_grace_s / self.dt_s))
        self.rngs = [np.random.default_rng() for _ in range(num_cars)]
        self.grip_rngs = [np.random.default_rng() for _ in range(num_cars)]
        self.state = self._empty_state()

    @property
    def num_cars(self) -> int:
        """N, the batch size (also `n`)."""
        return self.n

    # -- reset ---------------------------------------------------------------------------
    def _empty_state(self) -> CarState:
        n, z = self.n, np.zeros(self.n)
        return CarState(
            dyn=np.zeros((n, self.dynamics.state_dim)),
            held=np.tile(act.INITIAL_HELD, (n, 1)),
            gear=np.ones(n),
            steps=np.zeros(n, dtype=np.int64),
            s_m=z.copy(), su_m=z.copy(), su_start_m=z.copy(), next_line_m=z.copy(),
            timing=np.zeros(n, dtype=bool), lap_start_s=z.copy(),
            crossings=np.zeros(n, dtype=np.int64), session_laps=np.zeros(n, dtype=np.int64),
            lap_count=np.zeros(n, dtype=np.int64),
            lap_times_s=np.full((n, MAX_LAPS), np.nan), best_lap_s=np.full(n, np.nan),
            low_count=np.zeros(n, dtype=np.int64), low_armed=np.zeros(n, dtype=bool),
            distance_m=z.copy(), ret=z.copy(), reason=np.zeros(n, dtype=np.int64),
            frame=np.zeros((n, ob.FRAME_DIM)), control_report=np.zeros((n, 3)),
            past_frames=np.zeros((n, ob.HISTORY_LEN, ob.FRAME_DIM)),
            past_controls=np.zeros((n, ob.HISTORY_LEN, 3)),
            history=np.zeros(n, dtype=np.int64), obs=np.zeros((n, ob.OBS_DIM)),
            wheels_out=np.zeros(n, dtype=np.int64), raceline_s_m=z.copy(), gap_m=z.copy(),
            grip_scale=np.ones(n),
        )  # fmt: skip

    def seed(self, seeds: Sequence[int | None]) -> None:
        """One generator per car (car i of a vector env seeded like a single env), and one
        for its grip scale from the same seed (GRIP_STREAM)."""
        for i, s in zip(range(self.n), seeds, strict=True):
            self.rngs[i] = np.random.default_rng(s)
            self.grip_rngs[i] = np.random.default_rng(None if s is None else [s, GRIP_STREAM])

    def _raceline_pose(self, rl_s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (K, 2) and heading (K,) on the racing line, linear between 1 m nodes."""
        s = np.mod(rl_s_m, self._rl_len)
        x = np.interp(s, self._rl_s, self._rl_xy[:, 0], period=self._rl_len)
        y = np.interp(s, self._rl_s, self._rl_xy[:, 1], period=self._rl_len)
        m = len(self._rl_s)
        i = np.clip(np.searchsorted(self._rl_s, s, side="right") - 1, 0, m - 1)
        s_next = np.where(i + 1 < m, self._rl_s[(i + 1) % m], self._rl_len)
        f = (s - self._rl_s[i]) / (s_next - self._rl_s[i])
        h0, h1 = self._rl_heading[i], self._rl_heading[(i + 1) % m]
        return np.stack([x, y], axis=-1), h0 + f * np.angle(np.exp(1j * (h1 - h0)))

    def _vref(self, rl_s_m: np.ndarray) -> np.ndarray:
        """Feasible speed (K,) at racing-line arclengths: the mu = 1.0 reference profile."""
        return np.interp(rl_s_m, self._rl_s, self._rl_vref, period=self._rl_len)

    def start_poses(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Start xy (K, 2), yaw (K,), speed (K,) of cars `idx` (cfg.start), and on_line (K,):
        True for cars placed on the start line (their lap 1 is timed from t = 0). At rest on
        the line means the grid slot (centreline); 'flying' starts on the racing line."""
        k, mode = len(idx), self.cfg.start
        line_s = np.full(k, self._line_rl_s)
        if mode in ("line", "flying"):
            rl_s, on_line = line_s, np.ones(k, dtype=bool)
            speed = self._vref(rl_s) if mode == "flying" else np.zeros(k)
        else:
            n_u = 3 if mode == "mixed" else 2  # 'random' draws exactly what it always drew
            u = np.array([self.rngs[i].random(n_u) for i in idx]).reshape(k, n_u)  # (K, n_u)
            rl_s = u[:, 0] * self._rl_len
            lo, hi = self.cfg.random_start_speed_frac
            speed = (lo + (hi - lo) * u[:, 1]) * self._vref(rl_s)
            on_line = u[:, 2] < self.cfg.mixed_line_prob if mode == "mixed" else np.zeros(k, bool)
            rl_s, speed = np.where(on_line, line_s, rl_s), np.where(on_line, 0.0, speed)
        xy, yaw = self._raceline_pose(rl_s)
        if mode != "flying":  # at rest on the line: the grid slot, not the racing line
            xy = np.where(on_line[:, None], self._grid_xy[None], xy)
            yaw = np.where(on_line, self._grid_yaw, yaw)
        return xy, yaw, speed, on_line

    def start_gear(self, speed_mps: np.ndarray) -> np.ndarray:
        """The gear a car starts in at `speed_mps` (gearbox.start_gear), as a float column."""
        return start_gear(self.params, speed_mps).astype(float)

    def reset(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Reset cars `idx` (default all) to a start state; returns observations (N, 125)."""
        idx = np.arange(self.n) if idx is None else np.asarray(idx, dtype=np.int64)
        st, fresh = self.state, self._empty_state()
        xy, yaw, speed, on_line = self.start_poses(idx)
        for name in vars(fresh):
            if name in _SESSION_FIELDS:  # the track's state, not the car's
                continue
            value = getattr(fresh, name)
            if isinstance(value, np.ndarray):
                getattr(st, name)[idx] = value[idx]
        st.grip_scale[idx] = self.draw_grip_scale(idx)
        st.dyn[idx] = bucketed(self.dynamics.initial_state, (xy[:, 0], xy[:, 1], yaw, speed))
        st.gear[idx] = self.start_gear(speed)
        proj = bucketed(self.track.project, (xy, None))
        s0 = np.asarray(proj.s_m, float)
        # on the line, lap 1 is timed from t = 0; elsewhere (out-lap) the first crossing
        # starts the clock
        su = np.where(on_line, laps.wrap_delta(s0, self.length_m), s0)
        st.next_line_m[idx] = self.length_m
        st.timing[idx] = on_line
        st.s_m[idx], st.su_m[idx], st.su_start_m[idx] = s0, su, su
        self._observe(idx, first=True)
        return st.obs

    def draw_grip_scale(self, idx: np.ndarray) -> np.ndarray:
        """Grip scales (K,) of cars `idx` starting an episode: uniform in
        cfg.grip_scale_range from each car's grip generator; lo = hi draws nothing."""
        lo, hi = self.cfg.grip_scale_range
        if lo == hi:
            return np.full(len(idx), lo)
        return lo + (hi - lo) * np.array([self.grip_rngs[i].random() for i in idx])

    # -- step ----------------------------------------------------------------------------
    def grip(self) -> np.ndarray:
        """Grip multiplier (N,) passed to the dynamics: the surface's (Appendix B.2; green
        gains 1 % per `green_lap_gain` start-line crossings of the session, AC's LAP_GAIN, up
        to 1.00) times the episode's grip scale (1 unless cfg.grip_scale_range says other)."""
        base = np.full(self.n, self.cfg.base_grip)
        if self.cfg.surface == "green":
            gained = 0.01 * self.state.session_laps / self.cfg.green_lap_gain
            base = np.minimum(1.0, base + gained)
        return base * self.state.grip_scale

    def grip_scale(self) -> np.ndarray:
        """The episode's grip scale of each car (N,), a copy: what a dataset records per
        episode (cfg.grip_scale_range); 1 for the nominal car."""
        return self.state.grip_scale.copy()

    def session_laps(self) -> np.ndarray:
        """Start-line crossings of each car's session (N,) int: the green surface's rubber,
        which outlives episode resets (in Assetto Corsa the dynamic track belongs to the
        server session, not to the car). A copy; `restore_session` sets it."""
        return self.state.session_laps.copy()

    def restore_session(self, laps) -> None:
        """Set the session's crossings (N,) (or a scalar for all cars), e.g. when a
        finetuning run resumes; ValueError for negative or non-integer counts."""
        value = np.broadcast_to(np.asarray(laps), (self.n,))
        if value.dtype.kind not in "iu" or (value < 0).any():
            raise ValueError(f"session laps must be integers >= 0, got {laps!r}")
        self.state.session_laps[:] = value

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance all live cars; returns obs (N, 125), reward (N,), terminated (N,),
        truncated (N,). Cars already done must be reset first (they would stay frozen)."""
        st = self.state
        if st.tel is None:
            raise ResetNeeded("Cannot call step() before calling reset()")
        a = act.validate(action, self.n)
        live = st.reason == 0
        if not live.any():  # every car waits for its reset
            none = np.zeros(self.n, dtype=bool)
            return st.obs, np.zeros(self.n), none, none.copy()
        idx = slice(None) if live.all() else np.flatnonzero(live)  # slices avoid copies
        rows = np.arange(self.n)[idx]
        st.held[idx] = act.integrate(st.held[idx], a[idx], self.cfg.actions)
        control = act.to_control(st.held[idx], st.gear[idx])  # (K, 4)
        grip = self.grip()[idx]
        st.dyn[idx] = bucketed(self.dynamics.step, (st.dyn[idx], control, grip))
        st.steps[idx] += 1
        # push the previous frame into the history before observing the new one
        st.past_frames[idx] = np.roll(st.past_frames[idx], -1, axis=1)
        st.past_frames[idx, -1] = st.frame[idx]
        st.past_controls[idx] = np.roll(st.past_controls[idx], -1, axis=1)
        st.past_controls[idx, -1] = st.control_report[idx]
        st.history[idx] += 1
        prev_xy = np.stack([st.tel.x_m[idx], st.tel.y_m[idx]], axis=-1)
        t_prev = (st.steps[idx] - 1) * self.dt_s
        su_prev = st.su_m[idx].copy()  # idx may be a slice: a view
        r = np.zeros(self.n)
        r[idx] = self._observe(idx, first=False, control=control, grip=grip)
        # laps (progress-based, laps.py)
        crossed, lap_time, nl, timing, lap_start = laps.lap_crossings(
            su_prev, st.su_m[idx], st.next_line_m[idx], st.timing[idx], st.lap_start_s[idx],
            t_prev, self.dt_s, self.length_m,
        )  # fmt: skip
        st.next_line_m[idx], st.timing[idx], st.lap_start_s[idx] = nl, timing, lap_start
        st.crossings[idx] += crossed
        st.session_laps[idx] += crossed
        done_lap = ~np.isnan(lap_time)
        for j in np.flatnonzero(done_lap):  # a lap ends every few hundred steps: cheap
            i = rows[j]
            if st.lap_count[i] < MAX_LAPS:
                st.lap_times_s[i, st.lap_count[i]] = lap_time[j]
            st.best_lap_s[i] = np.fmin(st.best_lap_s[i], lap_time[j])
            st.lap_count[i] += 1
        tel = st.tel
        xy = np.stack([tel.x_m[idx], tel.y_m[idx]], axis=-1)
        st.distance_m[idx] += np.hypot(*(xy - prev_xy).T)
        st.ret[idx] += r[idx]
        # termination (Appendix B.3): crash, low speed; truncation: time limit
        st.low_count[idx], st.low_armed[idx] = laps.low_speed_counter(
            st.low_count[idx], st.low_armed[idx], tel.speed_mps[idx], st.steps[idx],
            self.cfg.low_speed_mps, self._grace_steps,
        )  # fmt: skip
        crash = st.wheels_out[idx] >= self.cfg.wheels_out_limit
        slow = st.low_count[idx] > self._low_steps
        limit = st.steps[idx] >= self.cfg.max_episode_steps
        code = np.select([crash, slow, limit], [1, 2, 3], 0)
        st.reason[idx] = code
        terminated = np.zeros(self.n, dtype=bool)
        truncated = np.zeros(self.n, dtype=bool)
        terminated[idx] = (code == 1) | (code == 2)
        truncated[idx] = code == 3
        return st.obs, r, terminated, truncated

    # -- observation ---------------------------------------------------------------------
    def _observe(
        self,
        idx: np.ndarray,
        first: bool,
        control: np.ndarray | None = None,
        grip: np.ndarray | None = None,
    ) -> np.ndarray:
        """Telemetry + geometry + observation of cars `idx`; returns their reward (K,)."""
        st = self.state
        if control is None:
            control = act.to_control(st.held[idx], st.gear[idx])
        if grip is None:
            grip = self.grip()[idx]
        tel = bucketed(self.dynamics.telemetry, (st.dyn[idx], control, grip))
        self._store_telemetry(idx, tel)
        xy = np.stack([tel.x_m, tel.y_m], axis=-1)  # (K, 2)
        proj = bucketed(self.track.project, (xy, None if first else st.s_m[idx]))
        s_new = np.asarray(proj.s_m, float)
        if not first:
            st.su_m[idx] += laps.wrap_delta(s_new - st.s_m[idx], self.length_m)
        st.s_m[idx] = s_new
        gap = -np.asarray(proj.raceline_offset_m, float)  # ACGym: negative on the left
        rl_s = np.asarray(proj.raceline_s_m, float)
        rays = bucketed(self._rays, (xy, tel.yaw_rad, s_new))  # (K, 11)
        curv = bucketed(
            self.track.raceline_curvature_ahead, (rl_s,), ob.CURVATURE_AHEAD_M
        )  # (K, 12)
        p = self.params
        wheels = wheel_positions(
            tel.x_m, tel.y_m, tel.yaw_rad, p.lf_m, p.lr_m, self.cfg.track_width_m
        )
        out = self._wheels_out(wheels, s_new, np.asarray(proj.center_offset_m, float))
        st.wheels_out[idx], st.raceline_s_m[idx], st.gap_m[idx] = out, rl_s, gap
        st.frame[idx] = ob.frame_values(
            tel.speed_mps, gap, tel.force_feedback, tel.rpm, tel.ay_g, tel.ax_g, tel.gear,
            tel.yaw_rate_radps, tel.vx_mps, tel.vy_mps, tel.slip_angle_deg, rays,
        )  # fmt: skip
        st.control_report[idx] = np.stack([tel.steer_wheel_deg, control[:, 1], control[:, 2]], -1)
        obs = ob.assemble(
            st.frame[idx], out >= self.cfg.wheels_out_limit, curv, st.control_report[idx],
            st.past_controls[idx], st.past_frames[idx], st.history[idx],
        )  # fmt: skip
        st.obs[idx] = obs
        if not first:  # automatic gearbox for the next step (pia.dynamics.gearbox)
            st.gear[idx] = shift(st.gear[idx], tel.rpm, throttle=control[:, 1])
        return reward(tel.speed_mps, gap, self.cfg.reward_alpha_per_m)

    def _wheels_out(self, wheels: np.ndarray, s_m: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
        """Wheels outside the borders (K,) for wheel positions (K, 4, 2).

        Only cars whose centre is within WHEEL_TEST_MARGIN_M of a border are tested with
        `track.contains`: a wheel is at most hypot(l_f, tw/2) = 1.83 m from the CoG and the
        signed distance to the centerline changes by at most the distance moved, so a car
        further inside has all four wheels on the track (same answer, 4 projections fewer).
        """
        widths_at = getattr(self.track, "widths_at", None)
        if widths_at is None:
            return (~bucketed(self.track.contains, (wheels, s_m))).sum(axis=1)
        wl, wr = widths_at(s_m)
        near = (offset_m > wl - WHEEL_TEST_MARGIN_M) | (offset_m < -wr + WHEEL_TEST_MARGIN_M)
        out = np.zeros(len(s_m), dtype=np.int64)
        if near.any():
            inside = bucketed(self.track.contains, (wheels[near], s_m[near]))
            out[near] = (~inside).sum(axis=1)
        return out

    def _rays(self, xy: np.ndarray, yaw_rad: np.ndarray, s_m: np.ndarray) -> np.ndarray:
        """ACGym's 11 border rays; the car's own s as the hint keeps them on its branch of
        the track (Suzuka's crossing) and saves a second projection."""
        return self.track.ray_distances(xy, yaw_rad, ob.RAY_ANGLES_RAD, ob.MAX_RAY_M, s_hint_m=s_m)

    def _store_telemetry(self, idx: np.ndarray | slice, tel: Telemetry) -> None:
        """Keep the latest telemetry of every car (rows `idx` updated)."""
        st = self.state
        if st.tel is None:
            if np.arange(self.n)[idx].shape[0] != self.n:
                raise RuntimeError("reset all cars before a partial reset")
            st.tel = Telemetry(**{k: np.array(v, dtype=float) for k, v in vars(tel).items()})
            return
        for k, v in vars(tel).items():
            getattr(st.tel, k)[idx] = v

    # -- info ----------------------------------------------------------------------------
    def info(self, i: int) -> dict:
        """The episode info of car i (what metrics.episode_metrics reads)."""
        st = self.state
        n_laps = int(st.lap_count[i])
        times = st.lap_times_s[i, : min(n_laps, MAX_LAPS)]
        return {
            "reason": REASONS[int(st.reason[i])],
            "lap_count": n_laps,
            "lap_times_s": [float(t) for t in times],
            "last_lap_s": float(times[-1]) if n_laps else None,  # None (JSON null): no lap
            "best_lap_s": float(st.best_lap_s[i]) if n_laps else None,
            "distance_m": float(st.distance_m[i]),
            "progress_m": float(st.su_m[i] - st.su_start_m[i]),
            "lap_progress": float(np.mod(st.s_m[i], self.length_m) / self.length_m),
            "episode_return": float(st.ret[i]),
            "episode_steps": int(st.steps[i]),
            "wheels_out": int(st.wheels_out[i]),
            "grip": float(self.grip()[i]),
            "session_laps": int(st.session_laps[i]),
        }

    def batch_info(self) -> dict[str, np.ndarray]:
        """The same as `info`, as arrays over all cars (vector env infos)."""
        st = self.state
        return {
            "reason": _REASON_NAMES[st.reason],
            "lap_count": st.lap_count.copy(),
            "lap_times_s": st.lap_times_s.copy(),
            "best_lap_s": st.best_lap_s.copy(),
            "distance_m": st.distance_m.copy(),
            "progress_m": st.su_m - st.su_start_m,
            "lap_progress": np.mod(st.s_m, self.length_m) / self.length_m,
            "episode_return": st.ret.copy(),
            "episode_steps": st.steps.copy(),
            "wheels_out": st.wheels_out.copy(),
            "grip": self.grip(),
            "session_laps": st.session_laps.copy(),
        }
