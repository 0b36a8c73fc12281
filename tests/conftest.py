"""Test tiers (STYLE.md #11): the fast default set always runs; `--slow` adds the long ones."""

import os
from pathlib import Path

import pytest

from pia import compile_cache

# JAX's persistent compilation cache, shared by the xdist workers and by the processes the
# tests spawn (experiment cells, CLI runs): a program compiled once in the suite is loaded,
# not compiled again, in the next process or for the next jit object of the same program.
# The cached executable is the compiled one, so results are the same bit for bit. It lives
# in the git-ignored .pytest_cache; set JAX_COMPILATION_CACHE_DIR to move it, or to "" to
# turn it off. pia.compile_cache keeps that setting and tells JAX (also one imported before
# this file, by a plugin), as it does for the command line.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax")
)
compile_cache.enable()


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False, help="run slow tests too")


def pytest_configure(config):
    """Hypothesis profiles (dev dependency): few examples in the default tier, more under
    --slow; derandomized and without an example database, so every run is the same."""
    try:
        from hypothesis import HealthCheck, settings
    except ImportError:
        return
    common = dict(
        deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
    )
    settings.register_profile("pia-default", max_examples=12, **common)
    settings.register_profile("pia-slow", max_examples=500, **common)
    settings.load_profile("pia-slow" if config.getoption("--slow") else "pia-default")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def tracks_dir() -> Path | None:
    """The TUMFTM racetrack database: $PIA_TRACKS_DIR, else ../shared/tracks beside the repo."""
    env = os.environ.get("PIA_TRACKS_DIR")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "tracks"
    return path if (path / "centerlines").is_dir() else None


@pytest.fixture
def real_tracks_dir() -> Path:
    path = tracks_dir()
    if path is None:
        pytest.skip("TUMFTM track database not found (set PIA_TRACKS_DIR)")
    return path


@pytest.fixture
def interrupt(monkeypatch):
    """interrupt(module, name, at): module.name raises KeyboardInterrupt on its `at`-th
    call (a crash mid-stage, for the resume tests); returns the function that restores it."""

    def make(module, name: str, at: int):
        real, calls = getattr(module, name), {"n": 0}

        def wrapped(*a, **k):
            calls["n"] += 1
            if calls["n"] == at:
                raise KeyboardInterrupt
            return real(*a, **k)

        monkeypatch.setattr(module, name, wrapped)
        return lambda: monkeypatch.setattr(module, name, real)

    return make
