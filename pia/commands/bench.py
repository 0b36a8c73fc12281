"""`cli.py bench [NAME ...]`: run the benchmark scripts in bench/ (they print figures)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def available() -> list[str]:
    return sorted(p.stem.removeprefix("bench_") for p in BENCH_DIR.glob("bench_*.py"))


def _run(args) -> int:
    names = args.names or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; available: {available()}")
    status = 0
    for name in names:
        script = BENCH_DIR / f"bench_{name}.py"
        print(f"== {script.relative_to(BENCH_DIR.parent)}", flush=True)
        status |= subprocess.call([sys.executable, str(script), *args.extra])
    return status


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="run benchmark scripts from bench/")
    p.add_argument("names", nargs="*", help=f"benchmarks to run (default: all): {available()}")
    p.add_argument("--extra", nargs="*", default=[], help="arguments passed to each script")
    p.set_defaults(func=_run)
