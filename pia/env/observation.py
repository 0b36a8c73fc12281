"""The 125-channel ACGym observation (Appendix B.3; ACGym `get_obs`), as one table of data.

Layout (reference/env.md has the full table, from ACGym's public code `get_obs`):

| idx     | n  | content                                                  |
|---------|----|----------------------------------------------------------|
| 0-13    | 14 | telemetry of the current step t                          |
| 14-24   | 11 | ray distances to the borders / 200 m                     |
| 25      | 1  | out-of-track flag (0/1)                                  |
| 26-37   | 12 | racing-line curvature at +0, +25, ..., +275 m / 0.1      |
| 38-46   | 9  | reported steer/450 (3), throttle (3), brake (3) at t-3..t-1 |
| 47-49   | 3  | reported steer/450, throttle, brake at t                 |
| 50-124  | 75 | the 25-value "basic" frame (idx 0-24) of t-3, t-2, t-1   |

The paper says "3 frames + previous 2 actions"; ACGym's code gives the layout above, which
we follow (reference/env.md, discrepancies). History blocks are zero until 3 past steps exist.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LAYOUT_NAME = "acgym-125-v1"
"""Recorded in dataset manifests: observations with another layout are not interchangeable."""

OBS_DIM = 125
FRAME_DIM = 25
"""The 'basic obs' frame: 14 telemetry channels + 11 rays (ACGym idx 0-24)."""
HISTORY_LEN = 3
"""Past steps stacked in the observation (ACGym `history`, current step excluded)."""
N_RAYS = 11
MAX_RAY_M = 200.0
"""ACGym `MAX_RAY_LEN`: ray scale and our maximum range (ACGym may return up to ~283 m)."""
RAY_ANGLES_RAD = np.linspace(-np.pi / 2, np.pi / 2, N_RAYS)
"""Ray directions relative to the heading, -90 (right) .. +90 deg (left), index 5 ahead."""
CURVATURE_AHEAD_M = np.arange(12) * 25.0
"""Look-ahead distances along the racing line: ACGym `get_curvature_segment(LapDist, 300, 12)`."""
CURVATURE_SCALE_1PM = 0.1
STEER_REPORT_DEG = 450.0
"""ACGym divides the reported steerAngle (deg) by 450 in the control-feedback channels."""


@dataclass(frozen=True)
class Channel:
    """One observation channel."""

    index: int
    """Position in the 125-vector."""
    name: str
    """ACGym channel name, with a `@t-k` suffix in the history blocks."""
    unit: str
    """Physical unit of the value before scaling."""
    scale: float
    """The observation holds value / scale."""
    group: str
    """'geometry' (gap, rays, out flag, curvature) or 'dynamics' (the rest), for F.4 masks."""


# ACGym `obs_channels_info`, in order: (name, unit, scale, group).
TELEMETRY_CHANNELS: tuple[tuple[str, str, float, str], ...] = (
    ("speed", "m/s", 80.0, "dynamics"),
    ("gap", "m", 10.0, "geometry"),
    ("LastFF", "-", 1.0, "dynamics"),
    ("RPM", "rpm", 10000.0, "dynamics"),
    ("accelX", "g", 5.0, "dynamics"),
    ("accelY", "g", 5.0, "dynamics"),
    ("actualGear", "AC gear (0=R,1=N,2=1st)", 8.0, "dynamics"),
    ("angular_velocity_y", "rad/s", float(np.pi), "dynamics"),
    ("local_velocity_x", "m/s", 80.0, "dynamics"),
    ("local_velocity_y", "m/s", 20.0, "dynamics"),
    ("SlipAngle_fl", "deg", 25.0, "dynamics"),
    ("SlipAngle_fr", "deg", 25.0, "dynamics"),
    ("SlipAngle_rl", "deg", 25.0, "dynamics"),
    ("SlipAngle_rr", "deg", 25.0, "dynamics"),
)
_RAYS = tuple((f"ray_{i}", "m", MAX_RAY_M, "geometry") for i in range(N_RAYS))
_FRAME = TELEMETRY_CHANNELS + _RAYS
_CONTROLS = (
    ("steer", "deg", STEER_REPORT_DEG, "dynamics"),
    ("accStatus", "-", 1.0, "dynamics"),
    ("brakeStatus", "-", 1.0, "dynamics"),
)


def _build_layout() -> tuple[Channel, ...]:
    rows: list[tuple[str, str, float, str]] = list(_FRAME)
    rows.append(("out_of_track", "0/1", 1.0, "geometry"))
    rows += [
        (f"curvature_{int(d)}m", "1/m", CURVATURE_SCALE_1PM, "geometry") for d in CURVATURE_AHEAD_M
    ]
    for name, unit, scale, group in _CONTROLS:  # grouped by channel, then t-3..t-1 (ACGym)
        rows += [(f"{name}@t-{k}", unit, scale, group) for k in (3, 2, 1)]
    rows += list(_CONTROLS)
    for k in (3, 2, 1):
        rows += [(f"{name}@t-{k}", unit, scale, group) for name, unit, scale, group in _FRAME]
    return tuple(Channel(i, *row) for i, row in enumerate(rows))


LAYOUT: tuple[Channel, ...] = _build_layout()
"""The 125 channels, in order: the single source for the env, the masks, docs and manifests."""

GEOMETRY_INDICES = np.array([c.index for c in LAYOUT if c.group == "geometry"], dtype=np.int64)
DYNAMICS_INDICES = np.array([c.index for c in LAYOUT if c.group == "dynamics"], dtype=np.int64)
SCALES = np.array([c.scale for c in LAYOUT])  # (125,)

assert len(LAYOUT) == OBS_DIM

_SL_FRAME = slice(0, FRAME_DIM)
_I_OUT = 25
_SL_CURV = slice(26, 38)
_SL_PAST_CONTROLS = slice(38, 47)
_SL_CONTROLS = slice(47, 50)
_SL_PAST_FRAMES = slice(50, 125)


def layout_table() -> list[dict]:
    """The layout as JSON-ready rows (dataset manifests, docs)."""
    return [c.__dict__.copy() for c in LAYOUT]


def frame_values(
    speed_mps: np.ndarray,
    gap_m: np.ndarray,
    force_feedback: np.ndarray,
    rpm: np.ndarray,
    ay_g: np.ndarray,
    ax_g: np.ndarray,
    gear: np.ndarray,
    yaw_rate_radps: np.ndarray,
    vx_mps: np.ndarray,
    vy_mps: np.ndarray,
    slip_angle_deg: np.ndarray,
    rays_m: np.ndarray,
) -> np.ndarray:
    """The unscaled 25-value frame (N, 25) in ACGym's channel order.

    `gear` is our 1..6 gear; ACGym's `actualGear` counts 0=R, 1=N, 2=1st, hence gear + 1.
    accelX is the lateral and accelY the longitudinal acceleration (ACGym: AccG[0], AccG[2]).
    """
    cols = [speed_mps, gap_m, force_feedback, rpm, ay_g, ax_g, gear + 1.0, yaw_rate_radps]
    cols += [vx_mps, vy_mps]
    return np.concatenate(
        [np.stack(cols, axis=-1), slip_angle_deg, rays_m], axis=-1
    )  # (N, 14 + 11)


def assemble(
    frame: np.ndarray,
    out_of_track: np.ndarray,
    curvature_1pm: np.ndarray,
    controls: np.ndarray,
    past_controls: np.ndarray,
    past_frames: np.ndarray,
    history_count: np.ndarray,
) -> np.ndarray:
    """Scaled observations (N, 125) from unscaled parts.

    Args:
        frame: (N, 25) current frame from `frame_values`.
        out_of_track: (N,) bool.
        curvature_1pm: (N, 12) racing-line curvature ahead, 1/m.
        controls: (N, 3) reported [steer_wheel_deg, throttle 0..1, brake 0..1] at t.
        past_controls: (N, 3, 3) the same at t-3, t-2, t-1 (axis 1 oldest first).
        past_frames: (N, 3, 25) frames of t-3, t-2, t-1.
        history_count: (N,) past steps available; history blocks are zero below 3 (ACGym).
    """
    n = frame.shape[0]
    obs = np.empty((n, OBS_DIM))
    obs[:, _SL_FRAME] = frame
    obs[:, _I_OUT] = out_of_track
    obs[:, _SL_CURV] = curvature_1pm
    obs[:, _SL_PAST_CONTROLS] = past_controls.transpose(0, 2, 1).reshape(n, 9)
    obs[:, _SL_CONTROLS] = controls
    obs[:, _SL_PAST_FRAMES] = past_frames.reshape(n, HISTORY_LEN * FRAME_DIM)
    obs /= SCALES
    obs[history_count < HISTORY_LEN, _SL_PAST_CONTROLS] = 0.0
    obs[history_count < HISTORY_LEN, _SL_PAST_FRAMES] = 0.0
    return obs
