"""`cli.py golden [SET ...]`: the one command behind golden/ (pia.golden).

python cli.py golden                          list the sets, their files and tests
python cli.py golden ode --regen --dry-run    regenerate in memory, say what would change
python cli.py golden ode --regen              write; refuses files whose arrays changed
python cli.py golden ode --regen --accept-changes   ... and overwrites them (deliberate:
                                              the commit says why the old numbers were
                                              wrong or what changed)
python cli.py golden iql --regen --keep-arrays   only the sidecars (a tolerance changed),
                                              where every array is within them; the
                                              committed arrays stay (another CPU's floats
                                              differ from the writer's in the last bits)
python cli.py golden track --actual DIR       compare a foreign implementation's outputs
                                              (DIR/track/oval_queries.npz, ...) with the
                                              golden files (reference/porting.md)
"""

from __future__ import annotations

import functools
from pathlib import Path


def _run(args) -> int:
    from pia import golden

    chosen = args.names or list(golden.SETS)
    unknown = [n for n in chosen if n not in golden.SETS]
    if unknown:
        raise ValueError(f"unknown golden set(s) {unknown}; available: {list(golden.SETS)}")
    chosen = [n for n in golden.SETS if n in chosen]  # the port's order: track before env
    say = functools.partial(print, flush=True)
    if args.regen and args.accept_changes and args.keep_arrays:
        raise ValueError("--accept-changes overwrites arrays, --keep-arrays keeps them: give one")
    if args.regen:
        return golden.regen(
            [(n, functools.partial(golden.build, n)) for n in chosen],
            accept_changes=args.accept_changes,
            dry_run=args.dry_run,
            out=say,
            keep_arrays=args.keep_arrays,
        )
    if args.accept_changes or args.dry_run or args.keep_arrays:
        raise ValueError("--accept-changes, --keep-arrays and --dry-run go with --regen")
    if args.actual is not None:
        return int(any([golden.check_actual(n, Path(args.actual), out=say) for n in chosen]))
    for name in chosen:
        s = golden.SETS[name]
        files = golden.committed(name)
        say(f"{name}: {s.what}")
        say(f"    golden/{name}/: {len(files)} files; module {s.module}; {', '.join(s.tests)}")
    say("(nothing written; --regen regenerates, --actual DIR checks a port's outputs)")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "golden", help="list, regenerate or check against the golden reference files"
    )
    p.add_argument("names", nargs="*", help="golden sets (default: all, in the port's order)")
    p.add_argument("--regen", action="store_true", help="regenerate golden/ from the code")
    p.add_argument(
        "--keep-arrays",
        action="store_true",
        help="with --regen: where arrays differ only within the (new) tolerances, rewrite "
        "the sidecar and keep the committed arrays",
    )
    p.add_argument(
        "--accept-changes",
        action="store_true",
        help="with --regen: overwrite files whose arrays changed (otherwise refused)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="with --regen: compare only, write nothing"
    )
    p.add_argument(
        "--actual",
        metavar="DIR",
        help="compare the .npz files under DIR (same relative paths as golden/) with the goldens",
    )
    p.set_defaults(func=_run)
