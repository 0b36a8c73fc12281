"""`cli.py track NAME [--plot out.png]`: load a track, print a summary, optionally draw it."""

from __future__ import annotations

import argparse

import numpy as np


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "track",
        help="summarise (and plot) a track",
        description="Load a built-in track, paper code, TUMFTM stem or centerline CSV; "
        "print its length, widths, corners and racing line; --plot writes a PNG.",
    )
    parser.add_argument("name", help="e.g. alder, oval, MNZ, Monza, path/to/track.csv")
    parser.add_argument("--tracks-dir", default=None, help="TUMFTM database ($PIA_TRACKS_DIR)")
    parser.add_argument("--plot", default=None, help="write a PNG of the track here")
    parser.set_defaults(func=run)


def summary(track) -> str:
    """A few lines a racing engineer would check first."""
    width = track.width_left_m + track.width_right_m
    kappa = np.abs(track.curvature_1pm)
    line_k = np.abs(track.raceline.curvature_1pm)
    straight = kappa < 1.0 / 1000.0
    return "\n".join(
        [
            f"track {track.name} ({track.source})",
            f"  lap length      {track.length_m:8.1f} m "
            f"(racing line {track.raceline.length_m:.1f} m)",
            f"  width           {width.min():5.1f} .. {width.max():5.1f} m "
            f"(mean {width.mean():.1f})",
            f"  tightest corner radius {1.0 / kappa.max():6.1f} m centerline, "
            f"{1.0 / line_k.max():6.1f} m racing line",
            f"  straight (R > 1 km)    {straight.mean() * 100:5.1f} % of the lap",
            f"  direction       {'anticlockwise' if _signed_area(track.xy) > 0 else 'clockwise'}",
            f"  start           ({track.start_xy[0]:.1f}, {track.start_xy[1]:.1f}) m, heading "
            f"{np.rad2deg(track.start_heading_rad):.1f} deg",
        ]
    )


def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def run(args: argparse.Namespace) -> int:
    from pia.track import load_track

    track = load_track(args.name, args.tracks_dir)
    print(summary(track))
    if args.plot:
        from pia.track.plot import plot_track

        print(f"  plot            {plot_track(track, args.plot)}")
    return 0
