#!/usr/bin/env python3
"""pia: one script for the whole PIA-MBRL pipeline. `python cli.py --help` lists the commands;
installed, the same commands run as `pia` (pia.commands.main)."""

import sys

from pia.commands import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
