"""`--executor local` leaves no cell running unseen: when its scheduler stops (SIGTERM, as a
batch system or `kill` sends; or SIGKILL, which leaves it no last word) the cells' processes
end too, and the cells are left for a rerun to resume."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

SCHEDULER = textwrap.dedent('''
    import os, sys, time
    from pathlib import Path
    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.local_executor import run_local
    from pia.experiments.plan import make_plan

    PIDS = Path(sys.argv[2])

    def sleepy(cell, attempt):
        """A cell that never ends; its pid goes to the pids file."""
        with open(PIDS, "a") as f:
            f.write(f"{os.getpid()}\\n")
        time.sleep(600)

    if __name__ == "__main__":
        plan = make_plan(EXPERIMENTS["tiny"], Path(sys.argv[1]), seeds=1)
        run_local(plan, jobs=1, execute=sleepy, log=lambda s: print(s, flush=True))
''')


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (ended, not yet reaped by init) counts as ended
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _start(tmp_path):
    script, pids = tmp_path / "scheduler.py", tmp_path / "pids"
    script.write_text(SCHEDULER)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "root"), str(pids)],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while not (pids.exists() and pids.read_text().strip()):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, "the cell's process never started"
        time.sleep(0.2)
    return proc, int(pids.read_text().split()[0])


@pytest.fixture
def cleanup():
    """Whatever the test's outcome, no scheduler or sleeping cell outlives it."""
    started = []

    def keep(proc, child):
        started.append((proc, child))
        return proc, child

    yield keep
    for proc, child in started:
        for pid in (proc.pid, child):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait(timeout=30)


def _gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    return not _alive(pid)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux process model")
def test_sigterm_to_the_scheduler_ends_its_cells(tmp_path, cleanup):
    proc, child = cleanup(*_start(tmp_path))
    assert _alive(child)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM
    assert "stopped 1 running cell(s)" in out and "rerun the command to resume" in out
    assert _gone_within(child, 15)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux process model")
def test_a_killed_scheduler_leaves_no_cell_running(tmp_path, cleanup):
    proc, child = cleanup(*_start(tmp_path))
    proc.kill()  # SIGKILL: no handler runs; the cell's process notices its parent is gone
    proc.wait(timeout=30)
    assert _gone_within(child, 15)
