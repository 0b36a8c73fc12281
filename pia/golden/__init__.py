"""Golden files at every boundary a port crosses, in the order a port checks them
(reference/porting.md): the track geometry and its queries, the two ODEs, the target
simulator, the environment's observations, the agents' networks, planners and updates.

One module for all of them:
- `compare` (pia.golden.compare): the one comparison of arrays with golden arrays, used by
  every golden test and by the check of a foreign implementation;
- `GoldenFile`, `write`, `load`, `validate`, `regen` (pia.golden.files): one sidecar schema
  (`SIDECAR_FIELDS`) and the regen that refuses to change a committed array silently;
- one generator per set, pia.golden.<set>.build() -> [GoldenFile], registered in `SETS`;
- one command: `python cli.py golden [SET ...] [--regen [--accept-changes] [--dry-run] |
  --actual DIR]` (pia.commands.golden).

The set modules import the code they lock down (JAX for the agents) only when asked for.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from pia.golden.compare import assert_match, compare, identical, tolerance
from pia.golden.files import (
    GOLDEN_DIR,
    SCHEMA,
    SIDECAR_FIELDS,
    GoldenFile,
    check_actual,
    committed,
    compare_file,
    load,
    regen,
    validate,
    write,
)

__all__ = [
    "GOLDEN_DIR",
    "SCHEMA",
    "SETS",
    "SIDECAR_FIELDS",
    "GoldenFile",
    "GoldenSet",
    "assert_match",
    "build",
    "check_actual",
    "committed",
    "compare",
    "compare_file",
    "identical",
    "load",
    "regen",
    "tolerance",
    "validate",
    "write",
]


@dataclass(frozen=True)
class GoldenSet:
    """One golden set: golden/<name>/, written by pia.golden.<name>.build()."""

    name: str
    what: str
    """One line: what the files hold (golden/README.md has the long version)."""
    tests: tuple[str, ...]
    """The test files that compare the code with it."""

    @property
    def module(self) -> str:
        return f"pia.golden.{self.name}"


SETS: dict[str, GoldenSet] = {
    s.name: s
    for s in (
        GoldenSet(
            "track",
            "built-in tracks' centreline, borders, racing line, gates; projection, rays, "
            "curvature, inside and lap-line queries",
            ("tests/test_track_golden.py",),
        ),
        GoldenSet(
            "ode",
            "Appendix C and simplified ODE trajectories, 8 manoeuvres each",
            ("tests/test_ode_golden.py",),
        ),
        GoldenSet(
            "target",
            "target-simulator trajectories of a fleet of 10 manoeuvres",
            ("tests/test_target_golden.py",),
        ),
        GoldenSet(
            "env",
            "RacingVectorEnv rollouts on golden tracks: observations, rewards, flags, infos "
            "(and the random cases' starts)",
            ("tests/test_env_golden.py", "tests/test_golden_env_starts.py"),
        ),
        GoldenSet(
            "tdmpc2",
            "TD-MPC2 parameters; encode, next, reward, Q, pi, plan and one update with "
            "stored noise",
            ("tests/test_agent_golden.py",),
        ),
        GoldenSet(
            "fowm",
            "FOWM state; TOLD outputs, plan with stored noise, one update",
            ("tests/test_agent_golden.py",),
        ),
        GoldenSet(
            "iql",
            "IQL state; V, Q, actor outputs, a sample from stored noise, one update",
            ("tests/test_agent_golden.py",),
        ),
        GoldenSet(
            "sac",
            "SAC state; policy, Q outputs, an action from stored noise, one update with its "
            "noise stored",
            ("tests/test_agent_golden.py",),
        ),
    )
}
"""Every golden set, in the order a port checks them (track first: the env reads it)."""


def build(name: str) -> list[GoldenFile]:
    """The files of set `name`, freshly generated (nothing written)."""
    if name not in SETS:
        raise ValueError(f"unknown golden set {name!r}; choose from {list(SETS)}")
    return importlib.import_module(SETS[name].module).build()
