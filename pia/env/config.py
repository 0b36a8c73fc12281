"""Configuration of the racing environment: one frozen dataclass, every field documented."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pia.env.actions import ActionConfig
from pia.params import SURFACE_GRIP

LOW_SPEED_RULES: dict[str, tuple[float, float]] = {
    "paper": (5.0 / 3.6, 2.0),
    "acgym": (1.0, 10.0),
}
"""Low-speed termination (threshold m/s, duration s): the paper's "< 5 km/h for > 2 s"
(Appendix B.3, E) or ACGym code's 1 m/s for 10 s (TERMINAL_LIMIT_PROGRESS_SPEED/JUDGE_TIMEOUT)."""

START_MODES = ("line", "flying", "random", "mixed")

REASONS = ("", "crash", "low_speed", "time_limit")
"""Episode end reasons ('' while running), coded 0..3 in the core's state."""


@dataclass(frozen=True)
class EnvConfig:
    """Static configuration of `RacingCore` / `RacingEnv` / `RacingVectorEnv`."""

    surface: str = "optimal"
    """'optimal' | 'green' | 'dusty': grip multiplier 1.00 / 0.94 / 0.86 (Appendix B.2)."""
    green_lap_gain: float = 132.0
    """Green surface: start-line crossings per +1 % of grip, up to 1.00 (Assetto Corsa's
    dynamic-track LAP_GAIN, "laps driven per 1 % of grip", of its green-like server preset;
    B.2's "grip gradually increases as more laps are driven"). The laps count over the whole
    session: they carry across episode resets (reference/env.md, Surfaces)."""
    reward_alpha_per_m: float = 1.0 / 12.0
    """alpha in r = v_kmh (1 - alpha |d|) / 300 (ACGym get_reward; Appendix B.3), 1/m."""
    low_speed_rule: str = "paper"
    """'paper' (5 km/h, 2 s) or 'acgym' (1 m/s, 10 s); see LOW_SPEED_RULES."""
    low_speed_grace_s: float = 5.0
    """The low-speed clock is armed once the car first reaches the threshold speed, or after
    this many seconds, so a car starting from rest is not terminated before it could move."""
    wheels_out_limit: int = 3
    """Terminated when this many wheels or more are outside the borders (Appendix B.3)."""
    track_width_m: float = 1.55
    """Lateral distance between left and right wheel centres of the F3 car, m (our value:
    FIA F3 cars have about 1.5-1.6 m; pia.params has no track width)."""
    max_episode_steps: int = 15000
    """Truncation: 600 s at 25 Hz (ACGym max_episode_py_time * 25)."""
    start: str = "line"
    """'line': on the racing line at the start line, at rest. 'flying': the same place at
    the reference-profile speed (lap 1 is a flying lap: evaluation, lap-time tables).
    'random': a seeded random point on the racing line at a feasible speed (data generation).
    'mixed': per reset, 'line' with probability `mixed_line_prob`, else 'random' (data that
    covers the standing start that finetuning episodes begin with, and the whole lap)."""
    random_start_speed_frac: tuple[float, float] = (0.4, 0.8)
    """'random' start: speed drawn uniformly in this fraction of the reference speed profile."""
    mixed_line_prob: float = 0.5
    """'mixed' start: probability that a reset starts at rest on the start line."""
    actions: ActionConfig = field(default_factory=ActionConfig)
    """Delta-action integration (pia.env.actions)."""
    grip_scale_range: tuple[float, float] = (1.0, 1.0)
    """Per-episode grip scale [lo, hi]: at each reset a car draws a multiplier uniformly in
    this range (from its own grip generator, seeded with the car) that multiplies the
    surface grip for the whole episode. Not in the observation: a policy must infer it, as
    it infers the grip in Assetto Corsa. (1, 1), the default, is the nominal car and draws
    nothing; lo = hi > 0 is a fixed scale. The ODE grip family of data generation
    (`buffer.ode_grip_range`, reference/sysid.md)."""

    def __post_init__(self) -> None:
        # Types first, so a string or NaN from a config file is named here, not met as a
        # numpy error (or a silent float limit) mid-episode.
        for name in ("max_episode_steps", "wheels_out_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"{name} must be an int, got {value!r}")
        for name in (
            "green_lap_gain", "reward_alpha_per_m", "low_speed_grace_s", "track_width_m",
            "mixed_line_prob",
        ):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not self.green_lap_gain > 0.0:
            raise ValueError(f"green_lap_gain must be > 0, got {self.green_lap_gain!r}")
        if not self.track_width_m > 0.0:
            raise ValueError(f"track_width_m must be > 0, got {self.track_width_m!r}")
        if not isinstance(self.actions, ActionConfig):
            raise ValueError(f"actions must be an ActionConfig, got {self.actions!r}")
        if self.surface not in SURFACE_GRIP:
            raise ValueError(f"surface {self.surface!r}: choose one of {sorted(SURFACE_GRIP)}")
        if self.low_speed_rule not in LOW_SPEED_RULES:
            raise ValueError(
                f"low_speed_rule {self.low_speed_rule!r}: choose one of {sorted(LOW_SPEED_RULES)}"
            )
        if self.start not in START_MODES:
            raise ValueError(f"start {self.start!r}: choose one of {START_MODES}")
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps}")
        if not 1 <= self.wheels_out_limit <= 4:
            raise ValueError(f"wheels_out_limit must be in 1..4, got {self.wheels_out_limit}")
        if not 0.0 <= self.mixed_line_prob <= 1.0:
            raise ValueError(f"mixed_line_prob must be in [0, 1], got {self.mixed_line_prob}")
        frac = self.random_start_speed_frac
        try:
            lo, hi = (float(v) for v in frac)
        except (TypeError, ValueError):
            raise ValueError(f"random_start_speed_frac must be (lo, hi), got {frac!r}") from None
        if not (np.isfinite(hi) and 0.0 <= lo <= hi):
            raise ValueError(f"random_start_speed_frac must be 0 <= lo <= hi, got {(lo, hi)}")
        scale = self.grip_scale_range
        numbers = (
            isinstance(scale, tuple | list)
            and len(scale) == 2
            and all(
                isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
                for v in scale
            )
        )
        if not numbers:
            raise ValueError(f"grip_scale_range must be two numbers (lo, hi), got {scale!r}")
        lo, hi = (float(v) for v in scale)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= hi):
            raise ValueError(f"grip_scale_range must be finite, 0 < lo <= hi, got {scale!r}")
        object.__setattr__(self, "grip_scale_range", (lo, hi))

    @property
    def base_grip(self) -> float:
        return SURFACE_GRIP[self.surface]

    @property
    def grip_family(self) -> bool:
        """True when episodes drive on another grip scale than the nominal 1."""
        return self.grip_scale_range != (1.0, 1.0)

    @property
    def low_speed_mps(self) -> float:
        return LOW_SPEED_RULES[self.low_speed_rule][0]

    @property
    def low_speed_s(self) -> float:
        return LOW_SPEED_RULES[self.low_speed_rule][1]


RULE_FIELDS = (
    "green_lap_gain", "reward_alpha_per_m", "low_speed_rule", "low_speed_grace_s",
    "wheels_out_limit", "track_width_m", "random_start_speed_frac", "actions",
)  # fmt: skip
"""The EnvConfig fields that set the rules of an episode (reward, termination, the car's width,
rolling starts, the green surface's gain, the action convention), as opposed to where and how
long it drives (surface, start, cap, grip range)."""


def changed_rules(cfg: EnvConfig) -> dict:
    """{field: value as JSON} of the RULE_FIELDS that differ from EnvConfig's defaults: what
    a dataset's manifest records (nothing for the defaults, so their manifests stay as before)."""
    import dataclasses

    default = EnvConfig()
    out = {}
    for name in RULE_FIELDS:
        value = getattr(cfg, name)
        if value != getattr(default, name):
            out[name] = dataclasses.asdict(value) if name == "actions" else value
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
