"""The parallel executors' loop (pia.experiments.schedule.run_cells) on a launcher that runs
nothing: datasets before the run cells that need them, at most `slots` at once, a failed
attempt tried again, a cell whose dataset failed reported as blocked; and the Ray glue on the
same rules with a command-free cell body (skipped without Ray)."""

import os
from pathlib import Path

import pytest

from pia.experiments.definitions import EXPERIMENTS
from pia.experiments.plan import make_plan
from pia.experiments.runner import CellFailed
from pia.experiments.schedule import run_cells


class FakeLauncher:
    """Starts nothing; ends attempts first in, first out, failing the (cell id, attempt)
    pairs in `fail`."""

    where = "in the fake"

    def __init__(self, fail=()):
        self.fail, self.started, self.queue, self.peak = set(fail), [], [], 0

    def start(self, cell, attempt):
        self.started.append((cell.id, attempt))
        self.queue.append((cell, attempt))
        self.peak = max(self.peak, len(self.queue))

    def wait(self):
        cell, attempt = self.queue.pop(0)
        if (cell.id, attempt) in self.fail:
            return cell.id, None, f"injected failure of {cell.id}"
        return cell.id, {"wall_s": 1.0, "host": "fake"}, None


def test_datasets_first_at_most_slots_at_once(tmp_path):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    fake, logs = FakeLauncher(), []
    result = run_cells(plan, fake, slots=2, log=logs.append)
    assert fake.peak == 2 and len(result["done"]) == 6 and not result["failed"]
    order = [cid for cid, _ in fake.started]
    for cell in plan.cells:  # no cell starts before every dataset cell it needs has ended
        for need in cell.needs:
            assert order.index(need) < order.index(cell.id)
    assert sum("ETA" in x for x in logs) == 6


def test_a_failed_attempt_is_retried_and_a_failed_dataset_blocks_its_readers(tmp_path):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    run0 = next(c for c in plan.cells if c.kind == "run" and c.seed == 0)
    data0 = run0.needs[0]
    fake = FakeLauncher(fail={(run0.id, 1)})
    result = run_cells(plan, fake, attempts=2, slots=1, log=lambda _: None)
    assert (run0.id, 2) in fake.started and run0.id in result["done"]
    fake, logs = FakeLauncher(fail={(data0, 1), (data0, 2)}), []
    result = run_cells(plan, fake, attempts=2, log=logs.append)
    assert list(result["failed"]) == [data0] and result["blocked"] == {run0.id: [data0]}
    assert run0.id not in {cid for cid, _ in fake.started}
    assert sum(f"{data0}: failed in the fake" in x for x in logs) == 2


def quick_execute(cell, attempt):
    """A cell body without a command: the scheduling alone."""
    if cell.kind == "run" and cell.seed == 1 and attempt == 1:
        raise CellFailed(f"cell {cell.id} failed (attempt 1): injected")
    return {"wall_s": 0.0, "host": "ray-worker", "attempts": attempt}


def test_ray_glue_runs_every_cell_and_retries_a_failed_one(tmp_path):
    ray = pytest.importorskip("ray")
    from pia.experiments.ray_executor import run_ray

    # workers import pia and this module (quick_execute travels by reference)
    paths = [str(Path(__file__).resolve().parents[1]), str(Path(__file__).parent)]
    env = {"PYTHONPATH": os.pathsep.join([*paths, os.environ.get("PYTHONPATH", "")])}
    ray.init(num_cpus=2, runtime_env={"env_vars": env}, include_dashboard=False)
    try:
        logs = []
        plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
        result = run_ray(plan, execute=quick_execute, log=logs.append)
    finally:
        ray.shutdown()
    assert len(result["done"]) == 6 and not result["failed"] and not result["blocked"]
    assert any("failed on a worker (attempt 1)" in x and "injected" in x for x in logs)
