"""Sub-commands of `cli.py`: each module defines `register(subparsers)`, which adds its
parser and sets `func` to the callable that runs it. Discovered in name order."""

import importlib
import pkgutil


def register_all(subparsers) -> None:
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{__name__}.{info.name}")
        module.register(subparsers)
