"""The target simulator behind the Dynamics protocol (registry name "target").

It stands in for Assetto Corsa (issue 5): a four-wheel model that differs from the Appendix C
ODE the way a racing simulator does (model.py has the equations, reference/target.md
maps them to their sources). Two backends run the same equations:

- "numpy": the float64 reference (golden files, tests);
- "jax": `step` jitted with `lax.fori_loop` over the substeps, in float64 (scoped
  `jax.enable_x64`, nothing global changes); tested equal to NumPy (tests/test_target_protocol.py).
  It is what makes a single car run hundreds of times faster than real time.

Telemetry may carry Gaussian sensor noise (noise_std scales the per-channel standard
deviations of TargetParams; drawn from a generator seeded by `seed`) and a one-step
observation latency (latency=1: telemetry reports the state before the last step, as ACGym's
asynchronous observations).
"""

from __future__ import annotations

import functools

import numpy as np

from pia.dynamics.gearbox import start_gear
from pia.dynamics.protocol import CONTROL_FIELDS, GRIP_RANGE, Telemetry
from pia.dynamics.target.model import (
    IDX,
    OBS_FIELDS,
    OBS_START,
    STATE_DIM,
    STATE_FIELDS,
    CarState,
    Command,
    constants,
    pack,
    snapshot,
    step_state,
    unpack,
)
from pia.dynamics.target.params import TARGET, TargetParams
from pia.jax_x64 import x64
from pia.params import F3, CarParams

BACKENDS = ("numpy", "jax")

STATE_LIMITS = {
    "vx_mps": 300.0, "vy_mps": 300.0, "yaw_rate_radps": 100.0,
    **{f"omega_{w}_radps": 3000.0 for w in ("fl", "fr", "rl", "rr")},
}  # fmt: skip
"""Largest |value| a state may hold (far beyond any F3 motion): larger is a corrupt state."""
_LIMIT_COLS = np.array([IDX[name] for name in STATE_LIMITS])
_LIMIT_VALUES = np.array(list(STATE_LIMITS.values()))
_GEAR_COLS = np.array([IDX["gear_engaged"], IDX["gear_target"]])


def _check_finite(name: str, a: np.ndarray, fields: tuple[str, ...] | None = None) -> None:
    if np.isfinite(a).all():
        return
    if fields is None:
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
        raise ValueError(f"{name} is NaN/inf at index {bad}")
    for i, field in enumerate(fields):
        col = a[:, i]
        if not np.isfinite(col).all():
            row = int(np.argwhere(~np.isfinite(col))[0, 0])
            raise ValueError(f"{name} field {field!r} is NaN/inf at batch index {row}")


class TargetDynamics:
    """Dynamics protocol (pia.dynamics.protocol) of the high-fidelity target simulator.

    Args:
        params: the car (Tables 3-5); None means pia.params.F3.
        noise_std: sensor-noise multiplier, >= 0 (0: exact telemetry).
        latency: observation latency in control steps, 0 or 1.
        seed: seed of the sensor-noise generator.
        target_params: the extra parameters; None means params.TARGET.
        backend: "jax" (jitted, the default: fast) or "numpy" (the reference, goldens); the
            two agree to ~1e-11 (tests/test_target_protocol.py).
    """

    name = "target"
    state_dim = STATE_DIM

    def __init__(
        self,
        params: CarParams | None = None,
        noise_std: float = 0.0,
        latency: int = 0,
        seed: int = 0,
        target_params: TargetParams | None = None,
        backend: str = "jax",
    ) -> None:
        if not (np.isfinite(noise_std) and noise_std >= 0.0):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std}")
        if latency not in (0, 1):
            raise ValueError(f"latency must be 0 or 1 control steps, got {latency}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.params = F3 if params is None else params
        self.target_params = TARGET if target_params is None else target_params
        self.noise_std = float(noise_std)
        self.latency = int(latency)
        self.seed = int(seed)
        self.backend = backend
        self._k = constants(self.params, self.target_params)
        lock = self.target_params.steer_lock_rad  # command bounds, Command's column order
        self._command_low = np.array([-lock, 0.0, 0.0, 1.0, -np.inf])
        self._command_high = np.array([lock, 1.0, 1.0, len(self.params.gear_ratios), np.inf])
        self._rng = np.random.default_rng(seed)
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (state, its snapshot)

    # --- protocol ---------------------------------------------------------------------------
    def initial_state(
        self, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray, speed_mps: np.ndarray
    ) -> np.ndarray:
        """(N, STATE_DIM) cars at the given poses rolling straight at `speed_mps`: wheels at
        free-rolling speed, no slip, lowest gear below gearbox.START_GEAR_RPM engaged, at rest
        suspension (no load transfer), steering centred."""
        cols = np.broadcast_arrays(
            *(
                np.atleast_1d(np.asarray(a, dtype=np.float64))
                for a in (x_m, y_m, yaw_rad, speed_mps)
            )
        )
        for name, col in zip(("x_m", "y_m", "yaw_rad", "speed_mps"), cols, strict=True):
            if col.ndim != 1:
                raise ValueError(f"{name} must be 1-D (N,), got shape {col.shape}")
            _check_finite(name, col)
        x, y, yaw, v = cols
        n = x.shape[0]
        k = self._k
        gear = start_gear(self.params, v).astype(float)
        zeros = np.zeros(n)
        s = CarState(
            x_m=x, y_m=y, yaw_rad=yaw, vx_mps=v, vy_mps=zeros, r_radps=zeros,
            omega_radps=v[:, None] / k.radius_m, alpha_rad=np.zeros((n, 4)),
            ax_lag_mps2=zeros, ay_lag_mps2=zeros, ax_mps2=zeros, ay_mps2=zeros,
            steer_wheel_rad=zeros, gear_engaged=gear, gear_target=gear, shift_timer_s=zeros,
            force_feedback=zeros,
        )  # fmt: skip
        return pack(np, s, snapshot(np, k, s))

    def step(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> np.ndarray:
        """State after one 40 ms control period (TargetParams.substeps fixed substeps).

        Args:
            state: (N, STATE_DIM) float64.
            control: (N, 4) [delta_cmd_rad (steering wheel), throttle, brake, requested gear].
                Throttle/brake are clipped to [0, 1], the steering command to the lock, the
                gear rounded and clipped to 1..6 (the gearbox applies the shift time).
            grip: (N,) or scalar surface grip multiplier in (0, 2].
        Raises:
            ValueError: malformed shapes, NaN/inf (naming the field), grip out of range.
        """
        state = self._check_state(state)
        u = self._command(control, grip, state.shape[0])
        if self.backend == "numpy":
            return step_state(np, self._k, state, Command(*u.T))
        return self._step_jax(state, u)

    def telemetry(self, state: np.ndarray, control: np.ndarray, grip: np.ndarray) -> Telemetry:
        """Telemetry of `state`. The control and grip are checked but not needed: the state
        holds the applied steering, the engaged gear and the last accelerations. With
        latency=1 the snapshot taken before the last step is reported; with noise_std > 0
        Gaussian noise is added to the sensor channels (velocities, yaw rate, accelerations,
        rpm, slip angles, force feedback; not to pose, gear or steering angle)."""
        # the very array the jitted step just returned (read-only, so unchanged since) needs
        # no second check: it is checked as input by the next step
        own = self._last is not None and state is self._last[0]
        if not own:
            state = self._check_state(state)
        self._check_control(control, grip, state.shape[0])
        if self.latency:
            obs = state[:, OBS_START:].copy()
        elif own or (self._last is not None and np.array_equal(self._last[0], state)):
            obs = self._last[1].copy()  # computed by the jitted step for this very state
        else:
            obs = snapshot(np, self._k, unpack(state))
        if self.noise_std > 0.0:
            obs = self._add_noise(obs)
        col = {name: obs[:, i] for i, name in enumerate(OBS_FIELDS)}
        return Telemetry(
            x_m=col["x_m"],
            y_m=col["y_m"],
            yaw_rad=col["yaw_rad"],
            vx_mps=col["vx_mps"],
            vy_mps=col["vy_mps"],
            yaw_rate_radps=col["yaw_rate_radps"],
            ax_g=col["ax_g"],
            ay_g=col["ay_g"],
            rpm=col["rpm"],
            gear=np.rint(col["gear"]).astype(np.int64),
            slip_angle_deg=obs[
                :, OBS_FIELDS.index("slip_fl_deg") : OBS_FIELDS.index("slip_rr_deg") + 1
            ],
            force_feedback=col["force_feedback"],
            steer_wheel_deg=col["steer_wheel_deg"],
        )

    def params_digest(self) -> str:
        """Car + target parameters + backend-independent settings that change observations."""
        return (
            f"{self.name}:{self.params.digest()}:{self.target_params.digest()}"
            f":noise{self.noise_std:g}:latency{self.latency}"
        )

    # --- helpers ----------------------------------------------------------------------------
    def _check_state(self, state: np.ndarray) -> np.ndarray:
        # one array operation per rule (a single car pays per call, not per field); the
        # message names the first offending field in STATE_LIMITS order, then its first row
        state = np.asarray(state, dtype=np.float64)
        if state.ndim != 2 or state.shape[1] != STATE_DIM:
            raise ValueError(f"state must have shape (N, {STATE_DIM}), got {state.shape}")
        _check_finite("state", state, STATE_FIELDS)
        over = np.abs(state[:, _LIMIT_COLS]) > _LIMIT_VALUES
        if over.any():
            j = int(np.argmax(over.any(axis=0)))
            row = int(np.argmax(over[:, j]))
            name, limit = list(STATE_LIMITS.items())[j]
            raise ValueError(
                f"state field {name!r} = {state[row, _LIMIT_COLS[j]]:.6g} at batch index {row} "
                f"is outside +-{limit:g}: not a state of this model"
            )
        gears = state[:, _GEAR_COLS]
        if ((gears < 1) | (gears > len(self.params.gear_ratios))).any():
            raise ValueError("state gear fields must lie in 1..6")
        return state

    def _check_control(
        self, control: np.ndarray, grip: np.ndarray, n: int
    ) -> tuple[np.ndarray, np.ndarray]:
        control = np.asarray(control, dtype=np.float64)
        if control.shape != (n, len(CONTROL_FIELDS)):
            raise ValueError(
                f"control must have shape ({n}, {len(CONTROL_FIELDS)}), got {control.shape}"
            )
        _check_finite("control", control, CONTROL_FIELDS)
        grip = np.asarray(grip, dtype=np.float64)
        if grip.ndim > 1 or (grip.ndim == 1 and grip.shape[0] != n):
            raise ValueError(f"grip must be a scalar or shape ({n},), got {grip.shape}")
        if not ((grip > GRIP_RANGE[0]).all() and (grip <= GRIP_RANGE[1]).all()):
            raise ValueError(
                f"grip must be finite in ({GRIP_RANGE[0]}, {GRIP_RANGE[1]}], got {grip}"
            )
        return control, grip

    def _command(self, control: np.ndarray, grip: np.ndarray, n: int) -> np.ndarray:
        """(N, 5) applied command, columns in Command's order: steering clipped to the lock,
        pedals to [0, 1], the gear rounded and clipped to 1..6, the grip broadcast."""
        control, grip = self._check_control(control, grip, n)
        cmd = np.empty((n, len(Command._fields)))
        cmd[:, :4] = control
        np.rint(cmd[:, 3], out=cmd[:, 3])
        cmd[:, 4] = grip
        np.clip(cmd, self._command_low, self._command_high, out=cmd)
        return cmd

    def _add_noise(self, obs: np.ndarray) -> np.ndarray:
        tp = self.target_params
        std = dict.fromkeys(OBS_FIELDS, 0.0)
        std.update(
            vx_mps=tp.noise_speed_mps, vy_mps=tp.noise_speed_mps,
            yaw_rate_radps=tp.noise_yaw_rate_radps, ax_g=tp.noise_accel_g, ay_g=tp.noise_accel_g,
            rpm=tp.noise_rpm, force_feedback=tp.noise_ff,
            **{f"slip_{w}_deg": tp.noise_slip_deg for w in ("fl", "fr", "rl", "rr")},
        )  # fmt: skip
        scale = self.noise_std * np.array([std[f] for f in OBS_FIELDS])  # (F,)
        return obs + scale * self._rng.standard_normal(obs.shape)

    @functools.cached_property
    def _jitted(self):
        """The compiled step of this car, looked up once per instance (the lru_cache behind
        it hashes both parameter dataclasses on every call, which a single car feels)."""
        return _jitted_step(self.params, self.target_params)

    def _step_jax(self, state: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Jitted step of (N, D) states under (N, 5) commands. The batch is padded (repeating
        row 0) to the next power of two, so an env stepping varying subsets of cars compiles
        at most log2(N) + 1 shapes."""

        n = state.shape[0]
        padded = 1 << max(n - 1, 0).bit_length()
        if padded != n:
            rows = np.concatenate([np.arange(n), np.zeros(padded - n, dtype=np.int64)])
            state, u = state[rows], u[rows]
        with x64():
            out, snap = self._jitted(state, u)
            out, snap = np.asarray(out)[:n], np.asarray(snap)[:n]
        # telemetry of the new state comes with the step; `telemetry` reuses it only for a
        # state equal in content (checked), so a modified state is never misreported
        out.setflags(write=False)  # a view of the device buffer already; made explicit
        self._last = (out, snap)
        return out


@functools.lru_cache(maxsize=8)
def _jitted_step(params: CarParams, target_params: TargetParams):
    """step_state under jax.jit for one car (shared by all instances: compiled once per
    batch shape). Call it inside `pia.jax_x64.x64()`."""
    import jax
    import jax.numpy as jnp

    k = constants(params, target_params)

    def f(state, command):  # (N, D), (N, 5): one argument each, less dispatch per call
        cmd = Command(*(command[:, i] for i in range(len(Command._fields))))
        out = step_state(jnp, k, state, cmd, loop=jax.lax.fori_loop)
        return out, snapshot(jnp, k, unpack(out))

    return jax.jit(f)


__all__ = ["TargetDynamics", "IDX", "STATE_FIELDS"]
