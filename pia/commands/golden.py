"""`cli.py golden [--regen]`: the one command behind golden/. Lists the seeded generators in
reference/golden_*.py; with --regen runs each of them with --regen (a deliberate act: commit
the new files with a message that says why the old numbers were wrong or what changed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SETS = ("env", "fowm", "iql", "ode", "target", "tdmpc2")
"""The golden sets, golden/<name>/ each written by reference/golden_<name>.py (listed with
their tests in golden/README.md); a generator not named here is an error, not a silent
extra set."""


def generators() -> list[Path]:
    """reference/golden_<name>.py of every set in `SETS`; RuntimeError naming a missing
    generator or one that is not listed."""
    found = sorted((ROOT / "reference").glob("golden_*.py"))
    names = tuple(p.stem.removeprefix("golden_") for p in found)
    if names != SETS:
        raise RuntimeError(
            f"reference/golden_*.py gives sets {list(names)}, pia/commands/golden.py SETS "
            f"lists {list(SETS)}: add the new set to SETS and golden/README.md"
        )
    return found


def _run(args) -> int:
    names = {p.stem.removeprefix("golden_"): p for p in generators()}
    chosen = args.names or sorted(names)
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise ValueError(f"unknown golden set(s) {unknown}; available: {sorted(names)}")
    if not args.regen:
        for name in chosen:
            print(f"{name}: python {names[name].relative_to(ROOT)} --regen -> golden/{name}/")
        print("(nothing written; pass --regen to regenerate)")
        return 0
    status = 0
    for name in chosen:
        print(f"== regenerating golden/{name}/", flush=True)
        status |= subprocess.call([sys.executable, str(names[name]), "--regen"], cwd=ROOT)
    return status


def register(subparsers) -> None:
    p = subparsers.add_parser("golden", help="list or regenerate the golden reference files")
    p.add_argument("names", nargs="*", help="golden sets (default: all)")
    p.add_argument("--regen", action="store_true", help="overwrite golden/ from the generators")
    p.set_defaults(func=_run)
