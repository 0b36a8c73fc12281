"""The cells as Ray tasks (`--executor ray`; optional extra `ray`, imported only here).

One task per cell with the cell's resource request (`Cell.resources`: CPUs, GPUs); the
dataset cells first, each run cell once every dataset cell it needs is done. Each task runs
`execute_cell` in a fresh worker process (max_calls=1), so the state files in the cell's
run directory record the outcome exactly as the sequential executor does: the experiment
root must be on a filesystem every node mounts at the same path. A task that fails (the
command's error, or the worker dying) is reported and submitted again, up to `attempts`
times; a cell never disappears silently: it ends done, failed (reported) or blocked by a
failed dataset cell (reported).
"""

from __future__ import annotations

import os
from collections.abc import Callable

from pia.experiments.plan import Cell, Plan
from pia.experiments.runner import CellFailed, execute_cell
from pia.experiments.schedule import run_cells


def _ray():
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--executor ray needs Ray: pip install 'pia[ray]' (or use --executor sequential)"
        ) from None
    return ray


def connect(address: str | None, **init_kwargs):
    """ray.init on `address` (else $RAY_ADDRESS, else a local Ray), once per process."""
    ray = _ray()
    if not ray.is_initialized():
        address = address or os.environ.get("RAY_ADDRESS") or None
        ray.init(address=address, **init_kwargs)
    return ray


def _call(execute: Callable[[Cell, int], dict], cell: Cell, attempt: int) -> dict:
    """The task body: `execute` travels with the task (cloudpickle), so tests can pass
    their own."""
    return execute(cell, attempt)


def run_ray(
    plan: Plan,
    execute: Callable[[Cell, int], dict] = execute_cell,
    attempts: int = 2,
    address: str | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Run the cells that are not done on a Ray cluster; the same return value as
    `runner.run_sequential`."""
    ray = connect(address)
    return run_cells(plan, _RayLauncher(ray, execute, log), attempts=attempts, log=log)


class _RayLauncher:
    """One Ray task per attempt, with the cell's resource request; Ray queues them."""

    where = "on a worker"

    def __init__(self, ray, execute: Callable[[Cell, int], dict], log: Callable[[str], None]):
        self.ray, self.execute, self.log = ray, execute, log
        self.remote = ray.remote(max_calls=1)(_call)
        self.pending: dict = {}  # ObjectRef -> cell id

    def start(self, cell: Cell, attempt: int) -> None:
        res = {k: v for k, v in cell.resources.items() if v}
        ref = self.remote.options(**res, max_retries=0).remote(self.execute, cell, attempt)
        self.pending[ref] = cell.id
        self.log(f"{cell.id}: submitted (attempt {attempt}, {res or 'default resources'})")

    def wait(self) -> tuple[str, dict | None, str | None]:
        (ref,), _ = self.ray.wait(list(self.pending), num_returns=1)
        cid = self.pending.pop(ref)
        try:
            return cid, self.ray.get(ref), None
        except Exception as err:  # the command's CellFailed, or the worker died
            cause = getattr(err, "cause", None)
            text = str(cause if isinstance(cause, CellFailed) else err).strip()
            return cid, None, text or type(err).__name__
