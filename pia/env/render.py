"""Top-down rendering (render_mode="rgb_array"): borders, racing line and the cars.

matplotlib is the optional `plot` extra: it is imported here, lazily, and its absence gives
a clear error instead of an ImportError deep inside gymnasium.
"""

from __future__ import annotations

import numpy as np

from pia.env.core import RacingCore, wheel_positions


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise RuntimeError(
            "render_mode='rgb_array' needs matplotlib: pip install 'pia[plot]'"
        ) from e
    return plt


def render_topdown(
    core: RacingCore, car: int | None = 0, size_px: int = 480, window_m: float | None = 120.0
) -> np.ndarray:
    """An RGB image (size_px, size_px, 3) uint8 of the track around `car` (all cars if None;
    `window_m=None` shows the whole track)."""
    plt = _pyplot()
    from matplotlib.collections import PolyCollection

    track, st, p = core.track, core.state, core.params
    dpi = 100
    fig = plt.figure(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    try:
        grass, asphalt = (0.35, 0.55, 0.3), (0.45, 0.45, 0.47)
        fig.patch.set_facecolor(grass)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        left, right = np.asarray(track.left_border_xy), np.asarray(track.right_border_xy)
        nxt = np.roll(np.arange(len(left)), -1)
        quads = np.stack([left, left[nxt], right[nxt], right], axis=1)  # (M, 4, 2)
        ax.add_collection(
            PolyCollection(quads, facecolors=asphalt, edgecolors=asphalt, linewidths=0.5)
        )
        for b in (left, right):
            ax.plot(*np.vstack([b, b[:1]]).T, color="white", lw=1.5)
        rl = np.asarray(track.raceline.xy)
        ax.plot(rl[:, 0], rl[:, 1], color=(0.9, 0.8, 0.2), lw=0.8, ls="--")
        tel = st.tel
        cars = np.arange(core.n) if car is None else np.array([car])
        if tel is not None:
            wheels = wheel_positions(
                tel.x_m[cars],
                tel.y_m[cars],
                tel.yaw_rad[cars],
                p.lf_m,
                p.lr_m,
                core.cfg.track_width_m,
            )  # (K, 4, 2) fmt: skip
            for k, w in enumerate(wheels):
                crashed = st.reason[cars[k]] == 1
                ax.fill(*w[[0, 1, 3, 2]].T, color="red" if crashed else "deepskyblue", lw=0)
        if window_m is not None and tel is not None and car is not None:
            cx, cy = tel.x_m[car], tel.y_m[car]
            ax.set_xlim(cx - window_m / 2, cx + window_m / 2)
            ax.set_ylim(cy - window_m / 2, cy + window_m / 2)
        else:
            allxy = np.concatenate([left, right])
            lo, hi = allxy.min(axis=0) - 5.0, allxy.max(axis=0) + 5.0
            half = 0.5 * float(np.max(hi - lo))
            mid = 0.5 * (lo + hi)
            ax.set_xlim(mid[0] - half, mid[0] + half)
            ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal", adjustable="datalim")
        ax.axis("off")
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)
    return img
