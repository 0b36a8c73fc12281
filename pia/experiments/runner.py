"""Cell state on disk, status with an ETA, and the in-process sequential executor.

A cell's state lives in its run directory, so any process (or Ray worker) sees it:

    cell.json          written when the cell finished: argv, wall time, attempts, host, CPU,
                       the code's commit (`code_commit`)
    cell-running.json  while a process runs it: pid, host, start time
    cell-failed.json   after a failed attempt: the error (removed when a later attempt succeeds)

A cell is done when cell.json is there and so is its output (RUN/report/appendix_e.csv for
run cells, RUN/buffer.json for dataset cells). Everything else resumes: rerunning the
experiment reruns `cli.py` on the cell's run directory, which continues where it stopped.
"""

from __future__ import annotations

import io
import json
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from pia.experiments.plan import Cell, Plan
from pia.pipeline.rundir import write_json_atomic

DONE, RUNNING, FAILED, LEFT = "done", "running", "failed", "left"


class CellFailed(RuntimeError):
    """A cell's command failed; the message says which cell and why."""


def cell_dir(plan: Plan, cell: Cell) -> Path:
    return plan.root / cell.id


def _output(cell: Cell) -> Path:
    run = cell.run_dir
    return run / "buffer.json" if cell.kind == "dataset" else run / "report" / "appendix_e.csv"


def _read(path: Path) -> dict | None:
    try:
        blob = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return blob if isinstance(blob, dict) else None


def _alive(marker: dict) -> bool:
    """Whether the process of a running marker still runs (another host: assumed so)."""
    if marker.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(marker.get("pid", -1)), 0)
    except (OSError, ValueError):
        return False
    return True


def cell_state(cell: Cell) -> str:
    run = cell.run_dir
    if (run / "cell.json").exists() and _output(cell).exists():
        return DONE
    marker = _read(run / "cell-running.json")
    if marker is not None and _alive(marker):
        return RUNNING
    return FAILED if (run / "cell-failed.json").exists() else LEFT


def wall_s(cell: Cell) -> float | None:
    blob = _read(cell.run_dir / "cell.json")
    return float(blob["wall_s"]) if blob and "wall_s" in blob else None


class _Tee(io.TextIOBase):
    """Writes through to a stream and keeps the last characters (the error line of a
    `cli.py` command, which reports bad inputs on stderr and returns 2)."""

    def __init__(self, stream, keep: int = 4000):
        self.stream, self.keep, self.tail = stream, keep, ""

    def write(self, text: str) -> int:
        self.tail = (self.tail + text)[-self.keep :]
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:  # progress bars draw as they would on the stream itself
        return self.stream.isatty()


def _in_process_argv(argv: tuple[str, ...]) -> list[str]:
    """The cell's command as this process runs it: dataset generation stays in this process
    (`--jobs 1`), since a runner is one cell per CPU (start one runner per core, or Ray
    workers); a dataset cell's second dataset (the driver's beside SAC's) is a minute's
    work. Not part of the cell's identity: the datasets are the same for any --jobs."""
    out = list(argv)
    return [*out, "--jobs", "1"] if out[0] in ("build-buffer", "run") else out


def execute_cell(cell: Cell, attempt: int = 1) -> dict:
    """Run one cell's `cli.py` command in this process (resuming its run directory) and
    record the outcome. Returns cell.json's content; CellFailed on any failure (recorded in
    cell-failed.json first, so a crash of the caller loses nothing)."""
    from pia.checkpoint import code_commit, cpu_model
    from pia.commands import main

    run = cell.run_dir
    run.mkdir(parents=True, exist_ok=True)
    marker = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
    write_json_atomic(run / "cell-running.json", marker)
    t0, stderr = time.perf_counter(), sys.stderr
    tee = sys.stderr = _Tee(stderr)
    try:
        try:
            code = main(_in_process_argv(cell.argv))
            error = None if code == 0 else f"`cli.py {cell.argv[0]}` exited {code}"
        except Exception as err:  # every failure of a cell is recorded
            error = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=6)}"
        finally:
            sys.stderr = stderr
        if error is None and not _output(cell).exists():
            error = f"`cli.py {cell.argv[0]}` returned 0 but wrote no {_output(cell)}"
        if error is not None:
            lines = [x for x in tee.tail.splitlines() if x.strip()][-3:]
            detail = error + ("\n" + "\n".join(lines) if lines else "")
            failure = {"error": detail, "attempt": attempt, "time": time.time()}
            write_json_atomic(run / "cell-failed.json", failure)
            raise CellFailed(f"cell {cell.id} failed (attempt {attempt}): {detail}")
        record = {"id": cell.id, "argv": list(cell.argv), "attempts": attempt,
                  "wall_s": time.perf_counter() - t0, "finished": time.time(),
                  "host": socket.gethostname(), "cpu": cpu_model(),
                  "code_commit": code_commit()}  # fmt: skip
        write_json_atomic(run / "cell.json", record)
        (run / "cell-failed.json").unlink(missing_ok=True)
        return record
    finally:
        (run / "cell-running.json").unlink(missing_ok=True)


def status(plan: Plan) -> dict:
    """Counts of cells per kind and state, the running and failed ones, and an ETA for the
    cells not done (mean wall time of the finished cells of each kind, one at a time)."""
    out: dict = {"cells": {}, "running": [], "failed": [], "eta_s": 0.0}
    for kind in ("dataset", "run"):
        cells = [c for c in plan.cells if c.kind == kind]
        states = [cell_state(c) for c in cells]
        counts = {s: states.count(s) for s in (DONE, RUNNING, FAILED, LEFT)}
        out["cells"][kind] = {"total": len(cells), **counts}
        walls = [w for c, s in zip(cells, states, strict=True) if s == DONE
                 for w in [wall_s(c)] if w is not None]  # fmt: skip
        todo = len(cells) - counts[DONE]
        if todo and not walls:
            out["eta_s"] = None
        elif out["eta_s"] is not None:
            out["eta_s"] += todo * (sum(walls) / len(walls) if walls else 0.0)
        for c, s in zip(cells, states, strict=True):
            if s == RUNNING:
                out["running"].append(c.id)
            elif s == FAILED:
                error = (_read(c.run_dir / "cell-failed.json") or {}).get("error", "?")
                out["failed"].append({"id": c.id, "error": error.splitlines()[0]})
    return out


def format_status(plan: Plan, st: dict) -> str:
    lines = [f"experiment {plan.experiment.name} ({plan.experiment.title}), preset "
             f"{plan.preset}, seeds {len(plan.seeds)}, root {plan.root}"]  # fmt: skip
    lines += [f"  note: {n}" for n in plan.notes]
    for kind, c in st["cells"].items():
        lines.append(f"  {kind} cells: {c['done']}/{c['total']} done, {c['running']} running, "
                     f"{c['failed']} failed, {c['left']} left")  # fmt: skip
    eta = st["eta_s"]
    lines.append("  ETA: " + ("unknown (no finished cell of a kind yet)" if eta is None
                              else f"{_hms(eta)} (one cell at a time)"))  # fmt: skip
    lines += [f"  running: {r}" for r in st["running"]]
    lines += [f"  failed: {f['id']}: {f['error']}" for f in st["failed"]]
    return "\n".join(lines)


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s"


def busy_here(cell: Cell) -> bool:
    """Whether a live process on this host runs the cell now (another `cli.py experiment`):
    executors leave it alone rather than run one run directory twice at once. A marker of
    another host cannot be checked from here; executors take such a cell over."""
    marker = _read(cell.run_dir / "cell-running.json")
    return marker is not None and marker.get("host") == socket.gethostname() and _alive(marker)


def todo_cells(plan: Plan, log: Callable[[str], None]) -> list[Cell]:
    """The cells an executor runs: not done, not running in a live process here, and (for a
    dataset cell) read by a run cell that is not done: a dataset whose every reader has
    finished is not generated again (e.g. after the small files of finished cells were
    restored from an export on a fresh machine)."""
    states = {c.id: cell_state(c) for c in plan.cells}
    needed = {n for c in plan.cells if c.kind == "run" and states[c.id] != DONE for n in c.needs}
    out = []
    for cell in plan.cells:
        if states[cell.id] == DONE:
            continue
        if cell.kind == "dataset" and cell.id not in needed:
            continue
        if busy_here(cell):
            log(f"{cell.id}: running in another process on this host; left to it")
            continue
        out.append(cell)
    return out


def blocked_by(cell: Cell, failed: set[str]) -> list[str]:
    return [n for n in cell.needs if n in failed]


def waits_on(cell: Cell, plan: Plan) -> list[str]:
    """The cells this one waits for because another process on this host runs them now: a
    dataset cell it needs, or the cell whose stage B it takes (`Cell.after`)."""
    ids = (*cell.needs, *cell.after)
    return [i for i in ids if cell_state(plan.cell(i)) != DONE and busy_here(plan.cell(i))]


EXPORTED = (
    "cell.json",
    "config.json",
    "buffer.json",
    "report/appendix_e.csv",
    "report/appendix_e.md",
    "report/methods.json",
    "episodes/*.json",
    "methods/*/episodes/*.json",
    "baselines.json",
)
"""The small files of a finished cell that `export` copies: what the tables, plots and
`--status` read, and the provenance (config, command, wall time, dataset fingerprints)."""


def export(plan: Plan, dest: Path) -> list[str]:
    """Copy the small files of every finished run cell to `dest` (the same tree as the
    root): a record of the results to commit, and, copied back into a root on a fresh
    machine, what lets the tables be rebuilt and the runner skip those cells (their datasets
    are then not regenerated). Dataset cells are not exported (their data is what is big).
    Returns the cell ids exported."""
    import shutil

    done = []
    for cell in plan.cells:
        if cell.kind != "run" or cell_state(cell) != DONE:
            continue
        src, dst = cell.run_dir, Path(dest) / cell.id
        for pattern in EXPORTED:
            for path in sorted(src.glob(pattern)):
                target = dst / path.relative_to(src)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(path, target)
        done.append(cell.id)
    return done


def run_sequential(
    plan: Plan,
    execute: Callable[[Cell, int], dict] = execute_cell,
    attempts: int = 2,
    log: Callable[[str], None] = print,
) -> dict:
    """Run every cell that is not done, in plan order (datasets first), in this process. A
    failed cell is tried `attempts` times, then reported; cells that need it are skipped
    and reported; cells that wait on cells another process runs now are left for a later
    run (so two processes can share a root). Returns {'done': [...ids run now], 'failed':
    {id: error}, 'blocked': {id: [needs]}, 'waiting': {id: [cells]}}."""
    todo = todo_cells(plan, log)
    done_now: list[str] = []
    failed: dict[str, str] = {}
    blocked: dict[str, list[str]] = {}
    waiting: dict[str, list[str]] = {}
    t0 = time.perf_counter()
    for k, cell in enumerate(todo, 1):
        if blocked_by(cell, set(failed)):
            blocked[cell.id] = blocked_by(cell, set(failed))
            log(f"[{k}/{len(todo)}] {cell.id}: skipped, needs failed {blocked[cell.id]}")
            continue
        busy_inputs = waits_on(cell, plan)
        if busy_inputs:
            waiting[cell.id] = busy_inputs
            log(f"[{k}/{len(todo)}] {cell.id}: left for later, waits on {waiting[cell.id]} "
                "(running in another process)")  # fmt: skip
            continue
        if cell_state(cell) == DONE:  # finished by another process since this run began
            log(f"[{k}/{len(todo)}] {cell.id}: done by another process meanwhile")
            continue
        if busy_here(cell):  # taken by another process since this run began
            log(f"[{k}/{len(todo)}] {cell.id}: running in another process on this host; left to it")
            continue
        for attempt in range(1, attempts + 1):
            log(f"[{k}/{len(todo)}] {cell.id}: start (attempt {attempt})")
            try:
                record = execute(cell, attempt)
            except CellFailed as err:
                log(f"[{k}/{len(todo)}] {err}")
                failed[cell.id] = str(err)
                continue
            failed.pop(cell.id, None)
            done_now.append(cell.id)
            elapsed = time.perf_counter() - t0
            left = len(todo) - k
            log(f"[{k}/{len(todo)}] {cell.id}: done in {record['wall_s']:.0f} s; "
                f"{left} left, ETA {_hms(elapsed / k * left)}")  # fmt: skip
            break
    return {"done": done_now, "failed": failed, "blocked": blocked, "waiting": waiting}
