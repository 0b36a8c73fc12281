"""The dependency-ordered loop of the parallel executors (`--executor local`, `--executor
ray`): a cell starts once every dataset cell it needs is done and the cells whose stage B it
takes have settled; a failed attempt goes back to the queue until `attempts` are spent;
cells that need a failed cell are reported as blocked. How a cell is started and how its
end is awaited is the executor's (`Launcher`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from pia.experiments.plan import Cell, Plan
from pia.experiments.runner import DONE, _hms, blocked_by, cell_state, todo_cells


class Launcher(Protocol):
    """An executor's two operations: start one attempt of a cell; wait for any started
    attempt to end, returning (cell id, cell.json's record or None, error text or None).
    `where` names where attempts run, for the log ('on a worker')."""

    where: str

    def start(self, cell: Cell, attempt: int) -> None: ...

    def wait(self) -> tuple[str, dict | None, str | None]: ...


def run_cells(
    plan: Plan,
    launcher: Launcher,
    attempts: int = 2,
    slots: int | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Run the cells of `plan` that are not done, at most `slots` at once (None: as many as
    are ready; Ray queues them by their resources). Returns {'done': [...ids run now],
    'failed': {id: error}, 'blocked': {id: [needs]}}, as `runner.run_sequential`."""
    todo = {c.id: c for c in todo_cells(plan, log)}
    done_ids = {c.id for c in plan.cells if cell_state(c) == DONE}
    elsewhere = {c.id for c in plan.cells} - set(todo)  # done, or run by another process
    done_now: list[str] = []
    failed: dict[str, str] = {}
    blocked: dict[str, list[str]] = {}
    tries: dict[str, int] = {}
    running: set[str] = set()
    t0 = time.perf_counter()

    def ready(cell: Cell) -> bool:
        """Its dataset cells done, and the cells whose stage B it takes settled (done,
        failed, blocked, or run elsewhere): without them it pretrains itself."""
        settled = done_ids | set(failed) | set(blocked) | elsewhere
        return all(n in done_ids for n in cell.needs) and all(a in settled for a in cell.after)

    waiting = list(todo.values())  # plan order: datasets first
    while waiting or running:
        for cell in [c for c in waiting if ready(c)]:
            if slots is not None and len(running) >= slots:
                break
            waiting.remove(cell)
            tries[cell.id] = tries.get(cell.id, 0) + 1
            launcher.start(cell, tries[cell.id])
            running.add(cell.id)
        for cell in [c for c in waiting if blocked_by(c, set(failed))]:
            waiting.remove(cell)
            blocked[cell.id] = blocked_by(cell, set(failed))
            log(f"{cell.id}: skipped, needs failed {blocked[cell.id]}")
        if not running:
            for cell in waiting:  # needs neither done nor running: another process has them
                blocked[cell.id] = [n for n in cell.needs if n not in done_ids]
                log(f"{cell.id}: left for later, needs {blocked[cell.id]} (not done here)")
            break
        cid, record, error = launcher.wait()
        running.discard(cid)
        if error is not None:
            first = (error.splitlines() or ["?"])[0]
            log(f"{cid}: failed {launcher.where} (attempt {tries[cid]}): {first}")
            if tries[cid] < attempts:
                waiting.insert(0, todo[cid])  # tried again before anything new
            else:
                failed[cid] = error
            continue
        done_ids.add(cid)
        done_now.append(cid)
        left = len(waiting) + len(running)
        finished = len(done_now) + len(failed)
        eta = (time.perf_counter() - t0) / finished * left
        log(f"{cid}: done in {record['wall_s']:.0f} s on {record.get('host', '?')}; "
            f"{left} left, ETA {_hms(eta)}")  # fmt: skip
    return {"done": done_now, "failed": failed, "blocked": blocked}
