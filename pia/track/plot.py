"""Draw a track: borders, racing line coloured by curvature, start line and direction.
matplotlib is imported here only (the optional `plot` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pia.track.geometry import Track


def plot_track(track: Track, path: str | Path, title: str | None = None) -> Path:
    """Write a PNG of the track to path and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(9, 8))
    for border in (track.left_border_xy, track.right_border_xy):
        loop = np.vstack([border, border[:1]])
        ax.plot(loop[:, 0], loop[:, 1], color="0.2", lw=0.8)
    line = np.vstack([track.raceline.xy, track.raceline.xy[:1]])
    segs = np.stack([line[:-1], line[1:]], axis=1)  # (P, 2, 2)
    kappa = track.raceline.curvature_1pm
    limit = max(float(np.percentile(np.abs(kappa), 99)), 1e-3)
    lc = LineCollection(segs, cmap="coolwarm", linewidths=1.6)
    lc.set_array(np.clip(kappa, -limit, limit))
    lc.set_clim(-limit, limit)
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, shrink=0.7, label="racing-line curvature (1/m, + = left)")
    h = track.start_heading_rad
    normal = np.array([-np.sin(h), np.cos(h)])
    a = track.start_xy + normal * track.width_left_m[0]
    b = track.start_xy - normal * track.width_right_m[0]
    ax.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=3)
    arrow = 0.04 * max(np.ptp(track.xy[:, 0]), np.ptp(track.xy[:, 1]))
    ax.annotate(
        "",
        xy=track.start_xy + arrow * np.array([np.cos(h), np.sin(h)]),
        xytext=track.start_xy,
        arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 2},
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{track.name}: {track.length_m:.0f} m")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
