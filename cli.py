#!/usr/bin/env python3
"""pia: one script for the whole PIA-MBRL pipeline. `python cli.py --help` lists the commands."""

import argparse
import sys

from pia.commands import register_all


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cli.py", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", required=True)
    register_all(subparsers)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as err:
        # Bad configuration, missing inputs, a file that cannot be read or written (OSError
        # names it): one clear line, no traceback.
        print(f"cli.py {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
