"""The `tiny` experiment for real (smoke preset, smaller: 4 dataset cells, 2 run cells):
tables equal to the cells' own metrics, resume that reruns nothing, and (with Ray installed)
the Ray executor on a local Ray giving exactly the sequential results, with a cell that
fails on a worker reported and rerun."""

import csv
import functools
import json
import os
from pathlib import Path

import numpy as np
import pytest

import cli
from pia import checkpoint
from pia.env.metrics import episode_metrics
from pia.experiments.definitions import EXPERIMENTS
from pia.experiments.plan import make_plan
from pia.experiments.runner import CellFailed, execute_cell

REPO = Path(__file__).resolve().parents[1]


def _per_seed(root: Path) -> list[dict]:
    with open(root / "tables" / "tiny" / "per_seed.csv", newline="") as f:
        return list(csv.DictReader(f))


def _episodes(root: Path) -> dict[str, str]:
    """Every finetuning episode summary of every run cell, by relative path."""
    return {str(p.relative_to(root)): p.read_text()
            for p in sorted(root.glob("cells/*/seed-*/episodes/finetune-*.json"))}  # fmt: skip


def assert_same_results(root: Path, sequential: Path, seeds: int = 2) -> None:
    """The tables rebuilt from `root`'s cells (its first `seeds` seeds) equal the sequential
    run's, seed for seed, and so does every finetuning episode summary."""
    assert cli.main(["experiment", "tiny", "--root", str(root), "--report-only",
                     "--no-plots", "--seeds", str(seeds)]) == 0  # fmt: skip
    assert _per_seed(root) == _per_seed(sequential)[:seeds]
    ours = _episodes(root)
    theirs = {k: v for k, v in _episodes(sequential).items()
              if int(k.split("/seed-")[1].split("/")[0]) < seeds}  # fmt: skip
    assert ours and ours.keys() == theirs.keys() and ours == theirs  # every episode, exactly


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    root = tmp_path_factory.mktemp("seq") / "root"
    assert cli.main(["experiment", "tiny", "--root", str(root), "--no-plots"]) == 0
    return root


def test_tables_are_the_cells_metrics(sequential):
    plan = make_plan(EXPERIMENTS["tiny"], sequential)
    rows = _per_seed(sequential)
    assert [r["seed"] for r in rows] == ["0", "1"]
    for cell, row in zip([c for c in plan.cells if c.kind == "run"], rows, strict=True):
        run = Path(cell.argv[cell.argv.index("--run-dir") + 1])
        eps = [json.loads(p.read_text()) for p in sorted(run.glob("episodes/finetune-*.json"))]
        assert len(eps) == 2
        m = episode_metrics(eps)
        assert float(row["best_reward"]) == m["best_reward"]
        with open(run / "report" / "appendix_e.csv", newline="") as f:
            report = list(csv.reader(f))[1]
        assert report[2] == f"{m['best_reward']:.2f}"  # the cell's own Appendix E row
    with open(sequential / "tables" / "tiny" / "tiny.csv", newline="") as f:
        agg = {r["metric"]: r for r in csv.DictReader(f)}
    rewards = [float(r["best_reward"]) for r in rows]
    assert float(agg["best_reward"]["mean"]) == pytest.approx(np.mean(rewards), rel=1e-12)
    assert min(rewards) <= float(agg["best_reward"]["ci_low"]) <= np.mean(rewards)
    assert agg["best_reward"]["paper_value"] == "8734.56"  # Table 7, RBR, PIA-MBRL-ODE
    md = (sequential / "tables" / "tiny" / "tiny.md").read_text()
    assert "↳ paper (Table 7, RBR: PIA-MBRL-ODE)" in md


def test_rerun_resumes_without_redoing_cells(sequential, capsys):
    stamps = {p: p.stat().st_mtime_ns for p in sequential.glob("*/*/seed-*/cell.json")}
    assert len(stamps) == 6
    for p in stamps:  # each records the code that made it (named when a root is refused)
        assert json.loads(p.read_text())["code_commit"] == checkpoint.code_commit()
    assert cli.main(["experiment", "tiny", "--root", str(sequential), "--no-plots"]) == 0
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert cli.main(["experiment", "tiny", "--root", str(sequential), "--status"]) == 0
    out = capsys.readouterr().out
    assert "dataset cells: 4/4 done" in out and "run cells: 2/2 done" in out


def flaky_execute(cell, attempt, marker_dir, seed=1):
    """execute_cell, except that the first attempt of `seed`'s run cell fails on the
    worker (a marker file remembers it across worker processes)."""
    marker = Path(marker_dir) / "failed-once"
    if cell.kind == "run" and cell.seed == seed and not marker.exists():
        marker.write_text(cell.id)
        raise CellFailed(f"cell {cell.id} failed (attempt {attempt}): injected worker failure")
    return execute_cell(cell, attempt)


def test_ray_executor_equals_sequential_and_reruns_a_failed_cell(sequential, tmp_path):
    ray = pytest.importorskip("ray")
    from pia.experiments.ray_executor import run_ray

    # workers import pia and this module (flaky_execute travels by reference)
    paths = [str(REPO), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]
    env = {"PYTHONPATH": os.pathsep.join(paths)}
    ray.init(num_cpus=2, runtime_env={"env_vars": env}, include_dashboard=False)
    try:
        root = tmp_path / "root"
        plan = make_plan(EXPERIMENTS["tiny"], root)
        logs = []
        execute = functools.partial(flaky_execute, marker_dir=str(tmp_path))
        result = run_ray(plan, execute=execute, log=logs.append)
    finally:
        ray.shutdown()
    assert (tmp_path / "failed-once").exists()
    failed_id = (tmp_path / "failed-once").read_text()
    assert any("failed on a worker" in x and failed_id in x for x in logs)  # reported
    assert not result["failed"] and len(result["done"]) == 6  # and rerun, not dropped
    record = json.loads((root / failed_id / "cell.json").read_text())
    assert record["attempts"] == 2
    assert_same_results(root, sequential)


def test_local_executor_equals_sequential_and_reruns_a_failed_cell(sequential, tmp_path):
    """`--executor local`: two cells at once in pinned spawned processes (seed 0's two
    dataset cells, then its run cell: each spawned cell compiles afresh, so one seed keeps
    this test short) give every episode of the sequential run exactly; a failed attempt is
    reported and rerun."""
    from pia.experiments.local_executor import run_local, usable_cpus

    jobs = min(2, len(usable_cpus()))
    root = tmp_path / "root"
    plan = make_plan(EXPERIMENTS["tiny"], root, seeds=1)
    logs = []
    execute = functools.partial(flaky_execute, marker_dir=str(tmp_path), seed=0)
    result = run_local(plan, jobs=jobs, execute=execute, log=logs.append)
    failed_id = (tmp_path / "failed-once").read_text()
    assert any("failed in its process" in x and failed_id in x for x in logs)  # reported
    assert not result["failed"] and len(result["done"]) == 3  # and rerun, not dropped
    assert json.loads((root / failed_id / "cell.json").read_text())["attempts"] == 2
    assert "injected worker failure" in (root / failed_id / "cell.log").read_text()
    assert_same_results(root, sequential, seeds=1)


def test_local_executor_reports_a_dead_process_and_refuses_impossible_jobs(tmp_path, capsys):
    from pia.experiments.local_executor import check_jobs, run_local, usable_cpus

    with pytest.raises(ValueError, match="--jobs 9999: this process may use"):
        check_jobs(9999)
    assert check_jobs(0) == len(usable_cpus())
    code = cli.main(["experiment", "tiny", "--root", str(tmp_path / "x"), "--jobs", "2"])
    assert code == 2 and "--jobs 2 is for --executor local" in capsys.readouterr().err
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path / "root", seeds=1)
    logs = []
    result = run_local(plan, jobs=1, execute=os_exit, attempts=2, log=logs.append)
    assert len(result["failed"]) == 2 and len(result["blocked"]) == 1  # 2 datasets, 1 run
    assert all("exit code 3 and no result" in e for e in result["failed"].values())
    assert sum("failed in its process" in x for x in logs) == 4  # each tried twice


def os_exit(cell, attempt):
    """A cell's process that dies without a word (as one killed or out of memory would)."""
    os._exit(3)
