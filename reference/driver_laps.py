"""Regenerate the reference-driver lap-time table of reference/env.md.

Drives the reference driver (default DriverConfig) with the chosen dynamics on every
built-in track and, with a track database, on every real circuit it can load; prints a
markdown table (standing first lap, best flying lap, the paper's AC lap time where the
circuit is one of its test tracks). `--write` replaces the table between the markers in
reference/env.md; without it nothing is written.

    python reference/driver_laps.py --tracks-dir ../shared/tracks [--dynamics ode] [--write]
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import re
import time
from pathlib import Path

import numpy as np

from pia.env.driver import DriverConfig, ReferenceDriver, drive
from pia.env.racing import make_core

PAPER_AC_LAP_S = {"IND": 60.0, "RBR": 84.0, "SIL": 112.0}
"""The paper's best AC lap times of the F3 car on its test tracks (Table 1, PIA-MBRL-ODE,
rounded as in the issue): targets of scale, not of equality (different car model)."""

BEGIN, END = "<!-- driver-laps:begin -->", "<!-- driver-laps:end -->"
DOC = Path(__file__).with_name("env.md")


def track_list(tracks_dir: str | None) -> list[tuple[str, str]]:
    """(label, load name) of the built-in tracks, then the paper codes, then the other real
    circuits of the database (each circuit once)."""
    from pia.track import builtin_track_names

    out = [(n, n) for n in builtin_track_names()]
    if tracks_dir is None:
        return out
    try:
        from pia.track import SPLITS

        codes = [c for split in SPLITS.values() for c in split]
    except ImportError:
        codes = list(PAPER_AC_LAP_S)
    for code in dict.fromkeys(codes):
        out.append((code, code))
    centerlines = Path(tracks_dir) / "centerlines"
    for csv in sorted(centerlines.glob("*.csv")):
        out.append((csv.stem, csv.stem))
    return out


def run_one(name: str, tracks_dir: str | None, dynamics: str, laps: int, mu: float) -> dict:
    t0 = time.perf_counter()
    core = make_core(1, name, dynamics, tracks_dir)
    driver = ReferenceDriver(core.track, DriverConfig(mu=mu))
    info = drive(core, driver.act, core.cfg.max_episode_steps, max_laps=laps)[0]
    times = info["lap_times_s"]
    return {
        "track": core.track.name,
        "length_m": core.length_m,
        "lap1_s": times[0] if times else math.nan,
        "best_flying_s": min(times[1:]) if len(times) > 1 else math.nan,
        "laps": len(times),
        "reason": info["reason"] or "ok",
        "wall_s": time.perf_counter() - t0,
    }


def table(rows: list[tuple[str, dict]], dynamics: str) -> str:
    head = (
        "| track | circuit | length (m) | lap 1, standing (s) | best flying lap (s) | "
        "avg speed (km/h) | paper AC best (s) | end |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for label, r in rows:
        best = r["best_flying_s"]
        vavg = 3.6 * r["length_m"] / best if not math.isnan(best) else math.nan
        paper = PAPER_AC_LAP_S.get(label)
        paper_txt = f"~{paper:.0f}" if paper else ""
        lines.append(
            f"| {label} | {r['track']} | {r['length_m']:.0f} | {r['lap1_s']:.2f} | {best:.2f} "
            f"| {vavg:.0f} | {paper_txt} | {r['reason']} |"
        )
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d")
    lines.append(
        f"\nGenerated {stamp} by `python reference/driver_laps.py --write` (dynamics "
        f"`{dynamics}`, DriverConfig defaults, surface optimal, numpy {np.__version__}, "
        f"{platform.machine()})."
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks-dir", default=None)
    ap.add_argument("--dynamics", default="ode")
    ap.add_argument("--laps", type=int, default=2, help="timed laps per track (>= 2)")
    ap.add_argument("--mu", type=float, default=DriverConfig.mu)
    ap.add_argument("--only", nargs="*", default=None, help="labels to run (default all)")
    ap.add_argument("--write", action="store_true", help="replace the table in env.md")
    args = ap.parse_args()
    rows = []
    done_tracks = set()
    for label, name in track_list(args.tracks_dir):
        if args.only and label not in args.only:
            continue
        try:
            r = run_one(name, args.tracks_dir, args.dynamics, args.laps, args.mu)
        except (ValueError, FileNotFoundError) as e:
            print(f"# skip {label}: {e}")
            continue
        if r["track"] in done_tracks:
            continue
        done_tracks.add(r["track"])
        rows.append((label, r))
        print(f"# {label:14s} {r['track']:24s} best {r['best_flying_s']:8.2f} s "
              f"({r['reason']}, {r['wall_s']:.0f} s wall)", flush=True)  # fmt: skip
    text = table(rows, args.dynamics)
    print(text)
    if args.write:
        doc = DOC.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"markers {BEGIN} / {END} not found in {DOC}")
        pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
        DOC.write_text(pattern.sub(lambda _: f"{BEGIN}\n{text}\n{END}", doc))
        print(f"# wrote {DOC}")


if __name__ == "__main__":
    main()
