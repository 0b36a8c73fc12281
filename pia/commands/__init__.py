"""Sub-commands of `cli.py` and of the installed `pia` command: each module defines
`register(subparsers)`, which adds its parser and sets `func` to the callable that runs it.
Discovered in name order. `main` is the one entry point of both."""

import argparse
import importlib
import pkgutil
import sys

from pia import compile_cache

DESCRIPTION = (
    "pia: one command for the whole PIA-MBRL pipeline (`python cli.py` in a checkout, `pia` "
    "once installed). `--help` after a sub-command lists its flags."
)


def register_all(subparsers) -> None:
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        module.register(subparsers)


def main(argv: list[str] | None = None, prog: str = "cli.py") -> int:
    """Parse `argv` (default sys.argv[1:]) and run the sub-command; returns the exit code.
    JAX's persistent compilation cache is on (pia.compile_cache: `PIA_JAX_CACHE_DIR=` turns
    it off)."""
    compile_cache.enable()
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    subparsers = parser.add_subparsers(dest="command", required=True)
    register_all(subparsers)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as err:
        # Bad configuration, missing inputs, a file that cannot be read or written (OSError
        # names it): one clear line, no traceback.
        print(f"{prog} {args.command}: error: {err}", file=sys.stderr)
        return 2


def console_main() -> int:
    """The `pia` console script ([project.scripts] in pyproject.toml)."""
    return main(prog="pia")
