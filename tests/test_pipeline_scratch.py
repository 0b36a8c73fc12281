"""Table 9's SCRATCH (`--method tdmpc2-scratch`, the paper's TD-MPC2-scratch): TD-MPC2 with
no offline data and no pretraining, finetuned online on the held-out task with batches of
its own episodes only; resumable like the other planners."""

import json

import jax
import numpy as np
from checkpoint_arrays import checkpoint_arrays

import cli
from pia import checkpoint
from pia.env.actions import ACT_DIM
from pia.env.observation import OBS_DIM
from pia.pipeline import buffer as buffer_mod
from pia.pipeline import finetune as finetune_mod

FAST = ["--preset", "smoke", "--method", "tdmpc2-scratch", "--finetune.episodes", "2",
        "--finetune.max_episode_steps", "40", "--finetune.updates_per_step", "0.2"]  # fmt: skip


def _no_offline(*a, **k):
    raise AssertionError("TD-MPC2 scratch opened B_offline")


def test_scratch_learns_online_only_from_the_initial_agent(tmp_path, monkeypatch):
    from pia.tdmpc2 import agent

    monkeypatch.setattr(finetune_mod, "open_offline", _no_offline)
    monkeypatch.setattr(buffer_mod, "open_offline", _no_offline)
    run_dir = tmp_path / "run"
    assert cli.main(["run", *FAST, "--run-dir", str(run_dir)]) == 0
    assert not (run_dir / "buffer.json").exists() and not (run_dir / "datasets").exists()
    mdir = run_dir / "methods" / "tdmpc2-scratch"
    ckpt = mdir / "checkpoints"
    # stage B is the agent as pretraining would start it: init(PRNGKey(seed)), no update
    meta = checkpoint.load_meta(ckpt / "pretrained")
    assert meta["stage"] == "pretrained" and meta["step"] == 0 and "buffer_sha256" not in meta
    state, tcfg = agent.load(ckpt / "pretrained")
    fresh = agent.init(jax.random.PRNGKey(0), tcfg, OBS_DIM, ACT_DIM)
    assert int(state.step) == 0
    for a, b in zip(jax.tree.leaves(state.params), jax.tree.leaves(fresh.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # stage C: both episodes ran and the online updates moved the agent
    eps = sorted((mdir / "episodes").glob("finetune-*.json"))
    assert len(eps) == 2
    steps = sum(json.loads(p.read_text())["episode_steps"] for p in eps)
    tuned, _ = agent.load(ckpt / "finetune-latest")
    assert (
        int(tuned.step)
        == sum(int(np.ceil(json.loads(p.read_text())["episode_steps"] * 0.2)) for p in eps)
        and steps > 0
    )
    before, after = (
        checkpoint_arrays(ckpt / "pretrained"),
        checkpoint_arrays(ckpt / "finetune-latest"),
    )
    assert any(not np.array_equal(before[k], after[k]) for k in before if k in after)
    table = (run_dir / "report" / "appendix_e.md").read_text()
    assert "| TD-MPC2 scratch (smoke, redwood, optimal) |" in table
    # a rerun resumes: nothing is collected or updated again
    assert cli.main(["run", *FAST, "--run-dir", str(run_dir)]) == 0
    again, _ = agent.load(ckpt / "finetune-latest")
    assert int(again.step) == int(tuned.step)
    assert len(list((mdir / "episodes").glob("finetune-*.json"))) == 2


def test_scratch_needs_no_buffer_and_is_a_planner(tmp_path, capsys):
    from pia.pipeline.methods import is_planner, needs_buffer

    assert is_planner("tdmpc2-scratch") and not needs_buffer("tdmpc2-scratch")
    assert needs_buffer("pia") and not needs_buffer("sac")
    code = cli.main(["run", "--preset", "smoke", "--method", "tdmpc2-scrach",
                     "--run-dir", str(tmp_path / "x")])  # fmt: skip
    assert code == 2 and "choose one of" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    code = cli.main(["finetune", "--preset", "smoke", "--method", "tdmpc2-scratch",
                     "--run-dir", str(tmp_path / "y")])  # fmt: skip
    assert code == 2
    assert "run `cli.py pretrain --method tdmpc2-scratch" in capsys.readouterr().err
    for method in ("tdmpc2-scratch", "sac", "sac-ode"):  # no stage B to adopt: said, not ignored
        code = cli.main(["pretrain", "--preset", "smoke", "--method", method, "--run-dir",
                         str(tmp_path / method), "--reuse-pretrained", str(tmp_path)])  # fmt: skip
        assert code == 2, method
        assert f"--method {method} has no pretrained checkpoint" in capsys.readouterr().err


def test_table_9_scratch_row_runs_in_the_synthetic_experiment(tmp_path):
    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.plan import make_plan

    experiment = EXPERIMENTS["synthetic"]
    plan = make_plan(experiment, tmp_path, seeds=1)
    scratch = [c for c in plan.cells if c.kind == "run" and c.row == "SCRATCH"]
    assert len(scratch) == len(experiment.tasks) == 2  # sequoia (the paper's) and the oval
    for cell in scratch:
        assert cell.needs == () and cell.after == ()  # no datasets, no shared stage B
        argv = list(cell.argv)
        assert argv[argv.index("--method") + 1] == "tdmpc2-scratch"
        assert "--reuse-pretrained" not in argv
