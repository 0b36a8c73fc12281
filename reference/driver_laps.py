"""Regenerate the reference-driver lap-time table of reference/env.md.

Drives the reference driver (default DriverConfig) with the chosen dynamics on every
built-in track and, with a track database, on the paper's circuits (its codes; `--all` adds
every other TUMFTM circuit); prints a markdown table of one flying lap per track (start
"flying": at the line at the reference speed) beside the paper's AC lap time where the
circuit is one of its test tracks. `--write` replaces the table between the markers in
reference/env.md; without it nothing is written. `--only` runs some labels (a partial run
is printed, not written).

    python reference/driver_laps.py --tracks-dir TUMFTM_DIR [--dynamics ode] [--write]
"""

from __future__ import annotations

import argparse
import datetime
import functools
import math
import multiprocessing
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


def track_list(tracks_dir: str | None, all_tumftm: bool) -> list[tuple[str, str]]:
    """(label, load name) of the built-in tracks, then the paper codes, then (all_tumftm)
    the other real circuits of the database; duplicates are dropped when run."""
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
    if all_tumftm:
        for csv in sorted((Path(tracks_dir) / "centerlines").glob("*.csv")):
            out.append((csv.stem, csv.stem))
    return out


def run_one(name: str, tracks_dir: str | None, dynamics: str, mu: float) -> dict:
    t0 = time.perf_counter()
    core = make_core(1, name, dynamics, tracks_dir, start="flying")
    driver = ReferenceDriver(core.track, DriverConfig(mu=mu))
    info = drive(core, driver.act, core.cfg.max_episode_steps, max_laps=1)[0]
    times = info["lap_times_s"]
    return {
        "track": core.track.name,
        "length_m": core.length_m,
        "flying_s": times[0] if times else math.nan,
        "reason": info["reason"] or "lap",
        "progress_m": info["progress_m"],
        "wall_s": time.perf_counter() - t0,
    }


def _run_labelled(item: tuple[str, str], args: argparse.Namespace) -> tuple[str, dict | None]:
    label, name = item
    try:
        r = run_one(name, args.tracks_dir, args.dynamics, args.mu)
    except (ValueError, FileNotFoundError) as e:
        print(f"# skip {label}: {e}", flush=True)
        return label, None
    print(f"# {label:14s} {r['track']:24s} lap {r['flying_s']:8.2f} s "
          f"({r['reason']}, {r['wall_s']:.0f} s wall)", flush=True)  # fmt: skip
    return label, r


def table(rows: list[tuple[str, dict]], dynamics: str) -> str:
    head = (
        "| track | circuit | length (m) | flying lap (s) | avg speed (km/h) | "
        "paper AC best (s) | result |\n|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for label, r in rows:
        lap = r["flying_s"]
        vavg = 3.6 * r["length_m"] / lap if not math.isnan(lap) else math.nan
        paper = PAPER_AC_LAP_S.get(label)
        paper_txt = f"~{paper:.0f}" if paper else ""
        result = r["reason"]
        if result != "lap":
            result += f" at {r['progress_m']:.0f} m"
        lines.append(
            f"| {label} | {r['track']} | {r['length_m']:.0f} | {lap:.2f} | {vavg:.0f} "
            f"| {paper_txt} | {result} |"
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
    ap.add_argument("--all", action="store_true", help="every TUMFTM circuit too")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes")
    ap.add_argument("--mu", type=float, default=DriverConfig.mu)
    ap.add_argument("--only", nargs="*", default=None, help="labels to run (default all)")
    ap.add_argument("--write", action="store_true", help="replace the table in env.md")
    args = ap.parse_args()
    todo = [
        (label, name) for label, name in track_list(args.tracks_dir, args.all)
        if not args.only or label in args.only
    ]  # fmt: skip
    job = functools.partial(_run_labelled, args=args)
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        results = pool.map(job, todo, chunksize=1)
    rows = []
    done_tracks = set()
    for label, r in results:
        if r is None or r["track"] in done_tracks:  # skipped, or a code for the same circuit
            continue
        done_tracks.add(r["track"])
        rows.append((label, r))
    text = table(rows, args.dynamics)
    print(text)
    if args.write and not args.only:
        doc = DOC.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"markers {BEGIN} / {END} not found in {DOC}")
        pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
        DOC.write_text(pattern.sub(lambda _: f"{BEGIN}\n{text}\n{END}", doc))
        print(f"# wrote {DOC}")


if __name__ == "__main__":
    main()
