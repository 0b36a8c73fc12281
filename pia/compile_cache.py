"""JAX's persistent compilation cache for the command line (`cli.py`, `pia`).

Every process of the pipeline compiles its jitted programs afresh: the env's fused step
(the ODE period, its telemetry and every track query; one program per track shape), the
TD-MPC2 update and planner, the SAC update. An experiment runs dozens of such processes (one
per cell), each paying the same compilations. With the cache on, a program compiled once on
this machine is loaded from disk in the next process. The cached executable is the one XLA
compiled, so results are the same bit for bit (JAX keys an entry on the program, the
compiler options and the jax / jaxlib versions).

Where: `$PIA_JAX_CACHE_DIR`, else `$XDG_CACHE_HOME/pia/jax` (default `~/.cache/pia/jax`),
capped at CACHE_MAX_BYTES where the `filelock` package is installed (JAX needs it to evict
the least recently used entries; without it the folder grows: delete it at will).
`PIA_JAX_CACHE_DIR=` (empty) turns it off. A `JAX_COMPILATION_CACHE_DIR` already in the
environment is JAX's own setting (the test suite sets it) and is left as it is.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

CACHE_ENV = "PIA_JAX_CACHE_DIR"
"""Where the command line keeps the cache; empty turns it off."""
JAX_ENV = "JAX_COMPILATION_CACHE_DIR"
MIN_COMPILE_TIME_S = 0.2
"""Programs that compile faster than this are not cached (JAX's default, 1 s, skips most of
the env's and agents' smaller programs)."""
CACHE_MAX_BYTES = 2 * 1024**3
"""Size cap of the cache directory."""


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pia" / "jax"


def enable() -> str | None:
    """Turn the cache on for this process and the processes it starts (through the
    environment); returns its directory, or None when it is off."""
    if JAX_ENV in os.environ:
        directory = os.environ[JAX_ENV] or None
    else:
        raw = os.environ.get(CACHE_ENV)
        directory = str(default_dir()) if raw is None else (raw or None)
        if directory is not None:
            try:
                Path(directory).mkdir(parents=True, exist_ok=True)
            except OSError as err:
                print(f"pia: compilation cache off: cannot create {directory} ({err}); "
                      f"set {CACHE_ENV} to a writable folder", file=sys.stderr)  # fmt: skip
                directory = None
        os.environ[JAX_ENV] = directory or ""
    settings = {"jax_persistent_cache_min_compile_time_secs": (MIN_COMPILE_TIME_S, float)}
    if importlib.util.find_spec("filelock") is not None:  # else JAX cannot read the cache
        settings["jax_compilation_cache_max_size"] = (CACHE_MAX_BYTES, int)
    for name, (value, _) in settings.items():
        os.environ.setdefault(name.upper(), str(value))
    if "jax" in sys.modules:  # already imported: its config read the environment then
        import jax

        jax.config.update("jax_compilation_cache_dir", directory)
        for name, (_, kind) in settings.items():
            jax.config.update(name, kind(os.environ[name.upper()]))
    return directory
