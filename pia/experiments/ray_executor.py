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
from pia.experiments.runner import (
    DONE,
    CellFailed,
    blocked_by,
    cell_state,
    execute_cell,
    todo_cells,
)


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
    remote = ray.remote(max_calls=1)(_call)
    todo = {c.id: c for c in todo_cells(plan, log)}
    done_ids = {c.id for c in plan.cells if cell_state(c) == DONE}
    done_now: list[str] = []
    failed: dict[str, str] = {}
    blocked: dict[str, list[str]] = {}
    tries: dict[str, int] = {}
    pending: dict = {}  # ObjectRef -> cell id
    elsewhere = {c.id for c in plan.cells} - set(todo)  # done, or run by another process

    def submit(cell: Cell) -> None:
        tries[cell.id] = tries.get(cell.id, 0) + 1
        res = {k: v for k, v in cell.resources.items() if v}
        ref = remote.options(**res, max_retries=0).remote(execute, cell, tries[cell.id])
        pending[ref] = cell.id
        log(f"{cell.id}: submitted (attempt {tries[cell.id]}, {res or 'default resources'})")

    def ready(cell: Cell) -> bool:
        """Its dataset cells done, and the cells whose stage B it takes settled (done,
        failed, blocked, or run elsewhere): without them it pretrains itself."""
        settled = done_ids | set(failed) | set(blocked) | elsewhere
        return all(n in done_ids for n in cell.needs) and all(a in settled for a in cell.after)

    waiting = list(todo.values())
    while waiting or pending:
        for cell in [c for c in waiting if ready(c)]:
            waiting.remove(cell)
            submit(cell)
        for cell in [c for c in waiting if blocked_by(c, set(failed))]:
            waiting.remove(cell)
            blocked[cell.id] = blocked_by(cell, set(failed))
            log(f"{cell.id}: skipped, needs failed {blocked[cell.id]}")
        if not pending:
            if waiting:  # needs that are neither done nor pending: never in this plan
                for cell in waiting:
                    blocked[cell.id] = [n for n in cell.needs if n not in done_ids]
                break
            continue
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        cid = pending.pop(ref)
        try:
            record = ray.get(ref)
        except Exception as err:  # the command's CellFailed, or the worker died
            cause = getattr(err, "cause", None)
            text = str(cause if isinstance(cause, CellFailed) else err).strip()
            log(f"{cid}: failed on a worker (attempt {tries[cid]}): {text.splitlines()[0]}")
            if tries[cid] < attempts:
                submit(todo[cid])
            else:
                failed[cid] = text
            continue
        done_ids.add(cid)
        done_now.append(cid)
        log(f"{cid}: done in {record['wall_s']:.0f} s on {record.get('host', '?')}")
    return {"done": done_now, "failed": failed, "blocked": blocked}
