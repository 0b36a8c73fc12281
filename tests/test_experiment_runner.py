"""The runner's bookkeeping with a stand-in for `cli.py` (no pipeline): resume, status and
ETA, failures retried and reported, cells blocked by a failed dataset reported."""

import json
import os
from pathlib import Path

import pytest

import cli
import pia.commands
from pia.experiments.definitions import EXPERIMENTS
from pia.experiments.plan import make_plan
from pia.experiments.runner import (
    DONE,
    FAILED,
    LEFT,
    RUNNING,
    cell_state,
    execute_cell,
    run_sequential,
    status,
)


class FakeCli:
    """Writes what a finished `cli.py build-buffer` / `run` leaves; fails for run dirs
    listed in `fail` (each entry once per listing) and counts calls per run dir."""

    def __init__(self):
        self.calls: list[str] = []
        self.argvs: list[list[str]] = []
        self.fail: list[str] = []

    def __call__(self, argv):
        run = Path(argv[argv.index("--run-dir") + 1])
        self.calls.append(str(run))
        self.argvs.append(list(argv))
        if str(run) in self.fail:
            self.fail.remove(str(run))
            raise RuntimeError("injected failure")
        out = run / ("buffer.json" if argv[0] == "build-buffer" else "report/appendix_e.csv")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("{}")
        return 0


@pytest.fixture
def fake(monkeypatch):
    f = FakeCli()
    monkeypatch.setattr(pia.commands, "main", f)
    return f


def test_resume_runs_each_cell_once(tmp_path, fake):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    assert status(plan)["cells"]["run"] == {"total": 2, "done": 0, "running": 0,
                                            "failed": 0, "left": 2}  # fmt: skip
    assert status(plan)["eta_s"] is None  # nothing finished: no estimate
    result = run_sequential(plan, log=lambda s: None)
    assert len(result["done"]) == 6 and not result["failed"]
    assert len(fake.calls) == 6
    assert run_sequential(plan, log=lambda s: None)["done"] == []  # rerun: nothing to do
    assert len(fake.calls) == 6
    st = status(plan)
    assert st["cells"]["dataset"]["done"] == 4 and st["eta_s"] == 0.0
    record = json.loads((tmp_path / plan.cells[-1].id / "cell.json").read_text())
    assert record["attempts"] == 1 and record["wall_s"] >= 0
    assert record["cpu"] and record["argv"] == list(plan.cells[-1].argv)  # the identity's
    # each cell generates its datasets in the runner's process: one cell per core
    assert all(a[-2:] == ["--jobs", "1"] and "--jobs" not in a[:-2] for a in fake.argvs)


def test_a_cell_without_its_output_is_not_done(tmp_path, fake):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    run_sequential(plan, log=lambda s: None)
    cell = plan.cells[-1]
    (tmp_path / cell.id / "report" / "appendix_e.csv").unlink()
    assert cell_state(cell) == LEFT
    assert run_sequential(plan, log=lambda s: None)["done"] == [cell.id]


def test_failures_are_retried_then_reported_and_block_their_dependents(tmp_path, fake):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    flaky, broken = plan.cells[-1], plan.cells[0]  # a run cell, seed 0's alder dataset
    fake.fail = [str(tmp_path / flaky.id)]  # fails once: the second attempt succeeds
    fake.fail += [str(tmp_path / broken.id)] * 2  # fails both attempts
    logs = []
    result = run_sequential(plan, log=logs.append)
    assert flaky.id in result["done"]
    assert list(result["failed"]) == [broken.id]
    assert "injected failure" in result["failed"][broken.id]
    dependent = next(c for c in plan.cells if c.kind == "run" and broken.id in c.needs)
    assert result["blocked"] == {dependent.id: [broken.id]}
    assert cell_state(broken) == FAILED and cell_state(dependent) == LEFT
    st = status(plan)
    assert st["failed"][0]["id"] == broken.id and st["cells"]["run"]["left"] == 1
    assert any("skipped, needs failed" in line for line in logs)
    # the rerun retries what failed and runs what it blocked
    result = run_sequential(plan, log=lambda s: None)
    assert set(result["done"]) == {broken.id, dependent.id} and not result["failed"]
    assert not (tmp_path / broken.id / "cell-failed.json").exists()


def test_running_marker_of_a_live_process_counts_as_running(tmp_path, fake):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    cell = plan.cells[0]
    run = tmp_path / cell.id
    run.mkdir(parents=True)
    import socket

    marker = {"pid": os.getpid(), "host": socket.gethostname(), "started": 0}
    (run / "cell-running.json").write_text(json.dumps(marker))
    assert cell_state(cell) == RUNNING
    logs = []
    run_sequential(plan, log=logs.append)  # another process runs it: left to that one
    assert str(run) not in fake.calls and any("left to it" in x for x in logs)
    marker["pid"] = 2**22 + 12345  # no such process: a crashed run is not 'running'
    (run / "cell-running.json").write_text(json.dumps(marker))
    assert cell_state(cell) == LEFT
    execute_cell(cell)
    assert cell_state(cell) == DONE and not (run / "cell-running.json").exists()


def test_cells_that_wait_on_another_process_are_left_for_later(tmp_path, fake):
    """Two processes on one root: a run cell whose dataset (or stage B owner) another live
    process runs now is not started on incomplete inputs; it is left, and reported."""
    import socket

    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    busy = plan.cells[0]  # seed 0's first dataset
    (tmp_path / busy.id).mkdir(parents=True)
    marker = {"pid": os.getpid(), "host": socket.gethostname(), "started": 0}
    (tmp_path / busy.id / "cell-running.json").write_text(json.dumps(marker))
    logs = []
    result = run_sequential(plan, log=logs.append)
    seed0 = next(c for c in plan.cells if c.kind == "run" and c.seed == 0)
    seed1 = next(c for c in plan.cells if c.kind == "run" and c.seed == 1)
    assert result["waiting"] == {seed0.id: [busy.id]}
    assert str(tmp_path / seed0.id) not in fake.calls and cell_state(seed1) == DONE
    assert any("waits on" in x for x in logs)
    (tmp_path / busy.id / "cell-running.json").unlink()
    assert run_sequential(plan, log=logs.append)["waiting"] == {}
    assert all(cell_state(c) == DONE for c in plan.cells)


def test_export_restores_finished_cells_without_regenerating_their_datasets(tmp_path, fake):
    """The small files of finished run cells, copied into a fresh root, make those cells
    done; the datasets only they read are not generated again; the rest still runs."""
    import shutil

    from pia.experiments.runner import export

    plan = make_plan(EXPERIMENTS["tiny"], tmp_path / "a")
    run_sequential(plan, log=lambda _: None)
    seed0 = next(c for c in plan.cells if c.kind == "run" and c.seed == 0)
    (seed0.run_dir / "episodes").mkdir()
    (seed0.run_dir / "episodes" / "finetune-0000.json").write_text("{}")
    (seed0.run_dir / "datasets" / "big.npy").parent.mkdir(parents=True)
    (seed0.run_dir / "datasets" / "big.npy").write_text("not exported")
    ids = export(plan, tmp_path / "export")
    assert (
        len(ids) == 2
        and (tmp_path / "export" / seed0.id / "episodes" / "finetune-0000.json").exists()
    )
    assert not (tmp_path / "export" / seed0.id / "datasets").exists()
    assert not any((tmp_path / "export").glob("datasets/*"))  # dataset cells: not exported
    fresh = make_plan(EXPERIMENTS["tiny"], tmp_path / "b")
    shutil.copytree(tmp_path / "export", tmp_path / "b")
    seed1 = next(c for c in fresh.cells if c.kind == "run" and c.seed == 1)
    shutil.rmtree(seed1.run_dir)  # as if seed 1 had not finished
    fake.calls.clear()
    run_sequential(fresh, log=lambda _: None)
    assert sorted(fake.calls) == sorted(str(fresh.root / i) for i in (*seed1.needs, seed1.id))
    assert fresh.run_cells(seed0.row, seed0.task)[0].episodes() == [{}]


def test_a_cell_finished_by_another_process_meanwhile_is_not_run_again(tmp_path, fake, monkeypatch):
    """A runner's list of cells is made at its start; a cell another runner finishes later
    is skipped, so its cell.json (wall time, attempts) stays the record of the real run."""
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    last = plan.cells[-1]
    record = {"id": last.id, "wall_s": 1234.0}

    def other_process_finishes_last(argv):
        if not (last.run_dir / "cell.json").exists():  # meanwhile, elsewhere
            out = last.run_dir / "report" / "appendix_e.csv"
            out.parent.mkdir(parents=True)
            out.write_text("{}")
            (last.run_dir / "cell.json").write_text(json.dumps(record))
        return fake(argv)

    monkeypatch.setattr(pia.commands, "main", other_process_finishes_last)
    logs = []
    run_sequential(plan, log=logs.append)
    assert str(last.run_dir) not in fake.calls
    assert json.loads((last.run_dir / "cell.json").read_text()) == record
    assert any("done by another process meanwhile" in x for x in logs)


def test_tasks_filter_and_unknown_task(tmp_path):
    plan = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("sac",), seeds=1, tasks=("oval",))
    assert {c.task for c in plan.cells if c.kind == "run"} == {"oval"}
    with pytest.raises(ValueError, match=r"--tasks \['monza'\]"):
        make_plan(EXPERIMENTS["rq1"], tmp_path, tasks=("monza",))


def test_cli_status_and_exit_code_on_failure(tmp_path, fake, capsys):
    root = tmp_path / "root"
    assert cli.main(["experiment", "tiny", "--root", str(root), "--status"]) == 0
    out = capsys.readouterr().out
    assert "run cells: 0/2 done" in out and "ETA: unknown" in out
    assert not root.exists()  # --status writes nothing
    plan = make_plan(EXPERIMENTS["tiny"], root)
    fake.fail = [str(root / plan.cells[1].id)] * 2
    monkey_code = cli.main(["experiment", "tiny", "--root", str(root), "--no-plots"])
    assert monkey_code == 1  # a failed cell is never silent
    out = capsys.readouterr().out
    assert "some cells failed" in out and plan.cells[1].id in out


def test_ray_executor_without_ray_says_how_to_get_it(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed here")
    root = tmp_path / "root"
    assert cli.main(["experiment", "tiny", "--root", str(root), "--executor", "ray"]) == 2
    assert "pia[ray]" in capsys.readouterr().err
    assert not root.exists()  # reported before any work


def test_only_seeds_runs_those_seeds_cells_and_the_tables_count_all(tmp_path, fake):
    """`--only-seeds 1`: seed 1's datasets and runs only, with the ids of the full plan, so a
    later full run (or the tables) finds them done; an unknown seed stops before work."""
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    one = plan.only_seeds((1,))
    assert one.cells and {c.seed for c in one.cells} == {1}
    assert {c.id for c in one.cells} == {c.id for c in plan.cells if c.seed == 1}
    run_sequential(one, log=lambda s: None)
    assert len(fake.calls) == len(one.cells)
    assert all("/seed-1" in c for c in fake.calls)
    st = status(plan)
    assert st["cells"]["run"]["done"] == len([c for c in one.cells if c.kind == "run"])
    run_sequential(plan, log=lambda s: None)  # the rest: seed 0 only
    assert len(fake.calls) == len(plan.cells)
    with pytest.raises(ValueError, match=r"--only-seeds \[5\]: not among the plan's seeds"):
        plan.only_seeds((5,))
