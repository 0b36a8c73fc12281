"""Methods of the paper's tables and the `cli.py` command that runs each.

PIA-MBRL-ODE (`pia`) and PIA-MBRL-AC (`pia-ac`) are `cli.py run` with and without ODE
datasets in the buffer. The baselines (FOWM, IQL, SAC scratch) are selected by a `--method`
flag of `cli.py run`, which other work adds: a baseline is available once that flag accepts
its name, and until then naming it is an error before any work.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache


class MethodUnavailable(ValueError):
    """A method or row that cannot run with this code yet (says what is missing)."""


@dataclass(frozen=True)
class Method:
    label: str
    """The paper's name of the method (Table 7's row)."""
    short: str
    """Its column name in Tables 1 and 2."""
    data: str
    """Offline data it pretrains on: 'sim+ode' (PIA-MBRL-ODE), 'sim' (AC data only), 'ode'
    (ODE data only: SAC + ODE's warm start), 'none'."""
    baseline: bool
    """Selected by `cli.py run --method NAME` (not there yet) rather than by the data."""


METHODS: dict[str, Method] = {
    "pia": Method("PIA-MBRL-ODE", "PIA-ODE", "sim+ode", baseline=False),
    "pia-ac": Method("PIA-MBRL-AC", "PIA-AC", "sim", baseline=False),
    "fowm": Method("FOWM", "FOWM", "sim", baseline=True),
    "iql": Method("IQL", "IQL", "sim", baseline=True),
    "sac": Method("SAC scratch", "SAC", "none", baseline=True),
    "tdmpc2-scratch": Method("TD-MPC2 scratch", "SCRATCH", "none", baseline=True),
    "sac-ode": Method("SAC + ODE", "SAC+ODE", "ode", baseline=True),
}
"""Every method an experiment may name (the paper's Tables 1, 2, 7)."""


@cache
def _run_methods() -> tuple[str, ...] | None:
    """The methods `cli.py run --method` accepts (the validated choices of RunConfig.method),
    or None while the run configuration has no such field."""
    import dataclasses

    from pia.pipeline.checks import RULE
    from pia.pipeline.config import RunConfig

    for f in dataclasses.fields(RunConfig):
        if f.name == "method":
            return tuple(f.metadata[RULE].allowed() or ())
    return None


def method_command(method: str) -> list[str]:
    """argv of `cli.py` that runs `method` (the run directory, seed and data flags follow).
    MethodUnavailable naming what is missing, for an unknown or not yet available method."""
    if method not in METHODS:
        raise MethodUnavailable(f"method {method!r}: unknown; choose one of {sorted(METHODS)}")
    if not METHODS[method].baseline:
        return ["run"]
    choices = _run_methods()
    if choices is None or method not in choices:
        have = "has no --method flag" if choices is None else f"--method accepts {list(choices)}"
        raise MethodUnavailable(
            f"method {method!r} ({METHODS[method].label}) is not available yet: `cli.py run` "
            f"{have}; the baselines are separate work. Leave it out (--methods, "
            "--skip-unavailable)."
        )
    return ["run", "--method", method]
