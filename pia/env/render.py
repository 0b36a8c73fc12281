"""Top-down rendering (render_mode="rgb_array") in plain NumPy: grass, the asphalt between
the borders, white border lines, the start line, the racing line dashed, and each car as a
body polygon with a pointed nose (its heading) over four dark wheels; a crashed car is red.

North-up, 4 px/m by default (a 120 m window on 480 px: a car is ~20 px long, the 12 m
track ~48 px wide). Polygons are filled by pia.env.canvas (nonzero winding, 2x2
supersampling); matplotlib is not needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pia.env.canvas import Canvas, View, ring_edges, strip_edges
from pia.env.core import RacingCore, wheel_positions
from pia.track.geometry import Track

GRASS = (62, 118, 58)
ASPHALT = (92, 92, 98)
LINE_WHITE = (236, 236, 236)
RACELINE = (232, 196, 64)
CAR = (30, 150, 255)
CAR_CRASHED = (220, 40, 40)
TYRE = (18, 18, 18)

BORDER_LINE_M = 0.6  # width of the painted border lines, inside the track
START_LINE_M = 1.0  # length (along the track) of the start/finish line
RACELINE_W_M = 0.3  # width of the racing-line dashes
DASH_M = 2.0  # racing line: DASH_M drawn, DASH_M gap
MARGIN_M = 5.0  # grass around the whole-track view
MIN_CAR_PX = 12.0  # cars are drawn at least this long (enlarged on a whole-track view)


@dataclass(frozen=True, eq=False)
class TrackLayers:
    """World-space edges (E, 2, 2) of each static layer of one track, painted in this order."""

    asphalt: np.ndarray
    lines: np.ndarray
    raceline: np.ndarray
    bbox_m: np.ndarray
    """(2, 2) [[x_min, y_min], [x_max, y_max]] of the borders."""


def _offset(xy: np.ndarray, heading_rad: np.ndarray, d_m: np.ndarray | float) -> np.ndarray:
    """Points (M, 2) moved d_m along the left normal of heading (M,)."""
    return xy + np.asarray(d_m)[..., None] * np.stack(
        [-np.sin(heading_rad), np.cos(heading_rad)], -1
    )


def _quads(a_xy: np.ndarray, b_xy: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Edges of the quads (a_i, a_i+1, b_i+1, b_i) of polylines a, b (K+1, 2) where keep (K,)."""
    quad = np.stack([a_xy[:-1], a_xy[1:], b_xy[1:], b_xy[:-1]], axis=1)[keep]  # (Q, 4, 2)
    return ring_edges(quad).reshape(-1, 2, 2)


@lru_cache(maxsize=8)
def track_layers(track: Track) -> TrackLayers:
    """The static layers of `track`, built once per track (the Track is immutable)."""
    c, h = np.asarray(track.xy), np.asarray(track.heading_rad)  # (M, 2), (M,)
    wl, wr = np.asarray(track.width_left_m), np.asarray(track.width_right_m)  # (M,)
    left, right = np.asarray(track.left_border_xy), np.asarray(track.right_border_xy)
    asphalt = strip_edges(left, right)
    lines = np.concatenate(
        [
            strip_edges(left, _offset(c, h, wl - BORDER_LINE_M)),
            strip_edges(_offset(c, h, -wr + BORDER_LINE_M), right),
        ]
    )
    # Start line: the quad across the track over the first START_LINE_M of arclength.
    s_line = np.array([0.0, START_LINE_M])
    c_line, h_line = track.centerline.point_at(s_line), track.heading_at(s_line)
    w_l, w_r = track.widths_at(s_line)
    start = _quads(_offset(c_line, h_line, w_l), _offset(c_line, h_line, -w_r), np.ones(1, bool))
    # Racing line resampled every 0.5 m; every other DASH_M of it drawn.
    rl = track.raceline.curve
    s = np.linspace(0.0, rl.length_m, max(int(rl.length_m / 0.5), 8) + 1)  # (K+1,)
    p, hr = rl.point_at(s), rl.heading_at(s)
    on = (np.floor(s[:-1] / DASH_M) % 2) == 0
    dashes = _quads(_offset(p, hr, 0.5 * RACELINE_W_M), _offset(p, hr, -0.5 * RACELINE_W_M), on)
    both = np.concatenate([left, right])
    bbox = np.stack([both.min(axis=0), both.max(axis=0)])
    return TrackLayers(asphalt, np.concatenate([lines, start]), dashes, bbox)


def car_polygons(
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    lf_m: float,
    lr_m: float,
    tw_m: float,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """World polygons of K cars (x_m, y_m, yaw_rad (K,), CoG and heading): bodies (K, 6, 2),
    hexagons pointed at the nose (lf + 1.3 m ahead of the CoG, the tail lr + 0.5 m behind),
    and tyres (K, 4, 4, 2), 0.7 x 0.4 m rectangles on wheel_positions. `scale` > 1 enlarges
    the drawing about the CoG (markers on a whole-track view)."""
    half_w = 0.5 * tw_m - 0.2  # the tyres show beside the body
    body_local = np.array(
        [
            [-lr_m - 0.5, -half_w],
            [lf_m - 0.1, -half_w],
            [lf_m + 1.3, -0.25 * half_w],
            [lf_m + 1.3, 0.25 * half_w],
            [lf_m - 0.1, half_w],
            [-lr_m - 0.5, half_w],
        ]
    )  # (6, 2) anticlockwise in the body frame (x forward, y left)
    tyre_local = np.array([[-0.35, -0.2], [0.35, -0.2], [0.35, 0.2], [-0.35, 0.2]])  # (4, 2)
    cos, sin = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)  # (K, 2, 2)
    cog = np.stack([x_m, y_m], -1)  # (K, 2)
    body = cog[:, None] + scale * np.einsum("kij,vj->kvi", rot, body_local)
    wheels = wheel_positions(x_m, y_m, yaw_rad, lf_m, lr_m, tw_m)  # (K, 4, 2)
    wheels = cog[:, None] + scale * (wheels - cog[:, None])
    tyres = wheels[:, :, None] + scale * np.einsum("kij,vj->kvi", rot, tyre_local)[:, None]
    return body, tyres


def render_topdown(
    core: RacingCore, car: int | None = 0, size_px: int = 480, window_m: float | None = 120.0
) -> np.ndarray:
    """An RGB image (size_px, size_px, 3) uint8 of the track around `car`, or of the whole
    track with all cars (`car=None` or `window_m=None`)."""
    layers = track_layers(core.track)
    tel = core.state.tel
    if window_m is not None and car is not None and tel is not None:
        view = View.centred(np.array([tel.x_m[car], tel.y_m[car]]), window_m, size_px)
    else:
        lo, hi = layers.bbox_m[0] - MARGIN_M, layers.bbox_m[1] + MARGIN_M
        view = View.centred(0.5 * (lo + hi), float(np.max(hi - lo)), size_px)
    canvas = Canvas(view, GRASS)
    canvas.fill(layers.asphalt, ASPHALT)
    if view.px_per_m * BORDER_LINE_M >= 1.0:  # thinner than a pixel they only alias
        canvas.fill(layers.lines, LINE_WHITE)
        canvas.fill(layers.raceline, RACELINE)
    if tel is not None:
        cars = np.arange(core.n) if car is None else np.array([car])
        p, tw = core.car, core.cfg.track_width_m
        scale = max(1.0, MIN_CAR_PX / (view.px_per_m * (p.lf_m + p.lr_m + 1.8)))
        body, tyres = car_polygons(
            tel.x_m[cars], tel.y_m[cars], tel.yaw_rad[cars], p.lf_m, p.lr_m, tw, scale
        )
        canvas.fill(ring_edges(tyres).reshape(-1, 2, 2), TYRE)
        crashed = core.state.reason[cars] == 1
        for ok, colour in ((~crashed, CAR), (crashed, CAR_CRASHED)):
            canvas.fill(ring_edges(body[ok]).reshape(-1, 2, 2), colour)
    return canvas.image()
