"""The cells on this machine's cores (`--executor local --jobs N`): N cells at once, each in
a fresh spawned process pinned to its own CPU with single-threaded XLA and BLAS.

That is how every cell of reference/results/ ran (one runner per core, `taskset -c K` with
the flags of `PINNED_ENV`), and it matters beyond speed: XLA's CPU results differ in the last
bits with its threading, so a cell is the same for the same seed only under the same
settings (reference/porting.md, "Across CPUs"). Each process runs `execute_cell` (the
sequential executor's body: the same state files in the cell's run directory) with its
output in RUN/cell.log, so the terminal shows the scheduler's lines only. A process that
raises or dies (killed, out of memory) is a failed attempt, reported and tried again. When
the scheduler itself stops (Ctrl-C, SIGTERM, an error, or killed outright) its cells' processes
end with it, so no cell goes on unseen; rerunning the command resumes them.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable
from multiprocessing.connection import wait as wait_any

from pia.experiments.plan import Cell, Plan
from pia.experiments.runner import execute_cell
from pia.experiments.schedule import run_cells

PINNED_ENV = {
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
"""The environment of each cell's process: one thread for XLA's CPU kernels and for BLAS."""


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (its affinity), in order."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this OS: every CPU, unpinned
        return list(range(os.cpu_count() or 1))


def check_jobs(jobs: int) -> int:
    """--jobs N in 1..usable CPUs (0: all of them); ValueError naming the flag."""
    cpus = len(usable_cpus())
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise ValueError(f"--jobs {jobs!r}: must be an integer >= 0 (0: one per CPU)")
    if jobs > cpus:
        raise ValueError(
            f"--jobs {jobs}: this process may use {cpus} CPUs; each cell takes one of its own"
        )
    return jobs or cpus


ORPHAN_POLL_S = 1.0
"""How often a cell's process checks that its scheduler is still alive."""


def _exit_when_orphaned(parent: int) -> None:
    """End this process once its parent is gone (the scheduler killed with SIGKILL, which
    leaves it no chance to stop its cells): the cell's state on disk resumes on a rerun."""
    while os.getppid() == parent:
        time.sleep(ORPHAN_POLL_S)
    os._exit(1)


def _child(execute: Callable[[Cell, int], dict], cell: Cell, attempt: int, cpu, conn) -> None:
    """A cell's process: pinned, output to RUN/cell.log, the outcome sent back on `conn`."""
    import sys

    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), daemon=True).start()
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    with open(cell.run_dir / "cell.log", "a", buffering=1) as out:
        sys.stdout = sys.stderr = out
        print(f"== {cell.id}, attempt {attempt}, CPU {cpu}", flush=True)
        try:
            conn.send(("ok", execute(cell, attempt)))
        except BaseException as err:  # noqa: BLE001  every failure goes back to the scheduler
            traceback.print_exc()
            conn.send(("error", str(err) or type(err).__name__))
        finally:
            out.flush()
            conn.close()


class _LocalLauncher:
    """Spawned processes, one per running cell, each on a free CPU of `cpus`."""

    where = "in its process"

    def __init__(self, execute, cpus: list[int | None], log: Callable[[str], None]):
        self.execute, self.free, self.log = execute, list(cpus), log
        self.ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: JAX state too
        self.running: dict = {}  # sentinel -> (cell id, process, connection, cpu)

    def start(self, cell: Cell, attempt: int) -> None:
        cpu = self.free.pop(0)
        parent, child = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_child, args=(self.execute, cell, attempt, cpu, child),
                                name=f"cell {cell.id}")  # fmt: skip
        saved = {k: os.environ.get(k) for k in PINNED_ENV}
        os.environ.update(PINNED_ENV)  # the child's environment is this one at start
        try:
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        self.running[proc.sentinel] = (cell.id, proc, parent, cpu)
        self.log(f"{cell.id}: started (attempt {attempt}) on CPU {cpu}; "
                 f"log {cell.run_dir / 'cell.log'}")  # fmt: skip

    def stop_all(self) -> list[str]:
        """End every running cell's process (SIGTERM, then SIGKILL after 10 s); their ids."""
        stopped = []
        for cid, proc, _conn, _cpu in self.running.values():
            proc.terminate()
            stopped.append(cid)
        for _cid, proc, conn, _cpu in self.running.values():
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()
        self.running.clear()
        return stopped

    def wait(self) -> tuple[str, dict | None, str | None]:
        (sentinel, *_) = wait_any(list(self.running))
        cid, proc, conn, cpu = self.running.pop(sentinel)
        proc.join()
        self.free.append(cpu)
        message = None
        try:
            if conn.poll():
                message = conn.recv()
        except (EOFError, OSError):
            message = None
        finally:
            conn.close()
        if message is None:
            return cid, None, f"the process ended with exit code {proc.exitcode} and no result"
        kind, payload = message
        return (cid, payload, None) if kind == "ok" else (cid, None, payload)


def run_local(
    plan: Plan,
    jobs: int = 0,
    execute: Callable[[Cell, int], dict] = execute_cell,
    attempts: int = 2,
    log: Callable[[str], None] = print,
) -> dict:
    """Run the cells that are not done, `jobs` at once on this machine (0: one per usable
    CPU); the same return value as `runner.run_sequential`."""
    n = check_jobs(jobs)
    cpus: list[int | None] = list(usable_cpus()[:n])
    if not hasattr(os, "sched_setaffinity"):
        cpus = [None] * n
    launcher = _LocalLauncher(execute, cpus, log)
    with _sigterm_as_exit():
        try:
            return run_cells(plan, launcher, attempts=attempts, slots=n, log=log)
        finally:
            stopped = launcher.stop_all()
            if stopped:
                log(f"stopped {len(stopped)} running cell(s): {', '.join(stopped)}; "
                    "rerun the command to resume them")  # fmt: skip


class _sigterm_as_exit:
    """SIGTERM raises SystemExit(143) while the scheduler runs, so its `finally` stops the
    cells' processes (Python's default SIGTERM ends the process without running it)."""

    def __enter__(self):
        self.saved = None
        if threading.current_thread() is threading.main_thread():
            self.saved = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise SystemExit(128 + signum)

    def __exit__(self, *exc):
        if self.saved is not None:
            signal.signal(signal.SIGTERM, self.saved)
        return False
