"""`cli.py drive`: run the reference driver on a track and print its lap times."""

from __future__ import annotations

import argparse
import json

from pia.env.config import EnvConfig
from pia.env.driver import DriverConfig, ReferenceDriver, drive
from pia.env.racing import DEFAULT_TRACK, make_core


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "drive", help="run the reference driver and print lap times", description=__doc__
    )
    p.add_argument("--track", default=DEFAULT_TRACK, help="built-in name, paper code or CSV")
    p.add_argument("--tracks-dir", default=None, help="TUMFTM racetrack-database folder")
    p.add_argument("--dynamics", default="ode", help="ode | ode_simplified | target")
    p.add_argument("--surface", default="optimal", help="optimal | green | dusty")
    p.add_argument("--laps", type=int, default=3, help="stop after this many timed laps")
    p.add_argument("--mu", type=float, default=DriverConfig.mu, help="driver grip assumption")
    p.add_argument("--max-steps", type=int, default=EnvConfig.max_episode_steps)
    p.add_argument("--json", action="store_true", help="print the episode info as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    core = make_core(
        1, args.track, args.dynamics, args.tracks_dir, surface=args.surface,
        max_episode_steps=args.max_steps,
    )  # fmt: skip
    driver = ReferenceDriver(core.track, DriverConfig(mu=args.mu))
    info = drive(core, driver.act, args.max_steps, max_laps=args.laps)[0]
    rc = 0 if info["lap_count"] > 0 else 1
    if args.json:
        print(json.dumps({"track": core.track.name, "dynamics": args.dynamics, **info}))
        return rc
    print(f"track {core.track.name} ({core.length_m:.0f} m), dynamics {args.dynamics}, "
          f"surface {args.surface}")  # fmt: skip
    for k, t in enumerate(info["lap_times_s"], start=1):
        print(f"  lap {k}: {t:8.3f} s")
    best = info["best_lap_s"]
    print(f"  best {best:.3f} s" if best is not None else "  no lap completed")
    end = info["reason"] or "stopped after the laps"
    print(f"  end: {end}, {info['distance_m']:.0f} m in {info['episode_steps']} steps")
    return rc
