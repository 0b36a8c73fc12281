"""Table 13's SAC + ODE (`--method sac-ode`, Appendix F.8): SAC updates on the ODE datasets
alone (stage B, resumable), then online SAC on the held-out task from that agent, with a
replay of its own episodes only."""

import dataclasses
import json

import jax
import numpy as np
import pytest
from checkpoint_arrays import checkpoint_arrays

import cli
from pia import checkpoint
from pia.pipeline import sac_stage
from pia.pipeline.config import BufferConfig, RunConfig
from pia.pipeline.rundir import RunDir

BASE = ["--preset", "smoke", "--method", "sac-ode", "--buffer.sim_tracks"]  # ODE data only


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("sac_ode") / "run"
    assert cli.main(["run", *BASE, "--run-dir", str(run_dir)]) == 0
    return run_dir


def test_warm_start_reads_the_ode_data_alone_then_sac_runs_online(straight, monkeypatch):
    from pia.commands.pipeline import builtin_presets
    from pia.sac import agent

    ck = straight / "methods" / "sac-ode" / "checkpoints"
    meta = checkpoint.load_meta(ck / "warm-start")
    assert meta["step"] == 100 and meta["format"] == sac_stage.WARM_FORMAT  # smoke: 100
    # the warm start's sampler holds the ODE datasets only
    import pia.store as store

    seen = []

    cls = store.TransitionSampler

    def spy(datasets, **kw):
        seen.extend(d.meta.source_id for d in datasets)
        return cls(datasets, **kw)

    monkeypatch.setattr(store, "TransitionSampler", spy)
    cfg = dataclasses.replace(RunDir(straight).load_config(), method="sac-ode")
    assert cfg.buffer.sim_tracks == () and cfg.sac == builtin_presets()["smoke"].sac
    other = RunDir(straight.parent / "other")
    other.root.mkdir()
    (other.root / "buffer.json").write_text((straight / "buffer.json").read_text())
    (other.root / "datasets").symlink_to(straight / "datasets")
    sac_stage.warm_start(other.for_method("sac-ode"), cfg)
    assert seen and set(seen) == {"ode"}
    # same seed, same warm start
    a, b = (
        checkpoint_arrays(ck / "warm-start"),
        checkpoint_arrays(other.for_method("sac-ode").checkpoints / "warm-start"),
    )
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    # stage C starts from it: the policy acts from the first step, no uniform phase
    sac = sac_stage.OnlineSAC(cfg)
    sac_stage.load_warm_start(RunDir(straight).for_method("sac-ode"), cfg, sac)
    assert sac.warm and not sac._collecting
    warm, _ = jax.tree.flatten(sac.state.policy_params)
    loaded = checkpoint.load(ck / "warm-start", {"agent": sac.state})["agent"]
    for x, y in zip(warm, jax.tree.leaves(loaded[0]), strict=False):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    obs = np.zeros(125, np.float32)
    key, sub = jax.random.split(sac.state.key)
    want = np.asarray(agent.act(sac.state.policy_params, obs[None], sub, sac.scfg))
    np.testing.assert_array_equal(sac.action(obs), want)
    # online: its replay holds its own transitions only, and the report has the row
    m = checkpoint.load_meta(ck / "sac-latest")
    eps = sorted((straight / "methods" / "sac-ode" / "episodes").glob("finetune-*.json"))
    steps = sum(json.loads(p.read_text())["episode_steps"] for p in eps)
    assert len(eps) == 2 and m["env_steps"] == steps and m["replay_size"] == steps
    assert "| SAC + ODE (smoke, redwood, optimal) |" in (
        straight / "report" / "appendix_e.md").read_text()  # fmt: skip


@pytest.mark.slow  # a second warm start, interrupted
def test_an_interrupted_warm_start_resumes_to_the_same_agent(straight, tmp_path, interrupt):
    from pia.sac import agent

    resumed = tmp_path / "b"
    restore = interrupt(agent, "update", 50)  # smoke: checkpoint every 20 of 100 updates
    with pytest.raises(KeyboardInterrupt):
        cli.main(["run", *BASE, "--run-dir", str(resumed)])
    restore()
    ck = resumed / "methods" / "sac-ode" / "checkpoints"
    assert checkpoint.load_meta(ck / "warm-start-latest")["step"] == 40
    assert not (ck / "warm-start.json").exists()
    assert cli.main(["pretrain", *BASE, "--run-dir", str(resumed)]) == 0
    a = checkpoint_arrays(straight / "methods" / "sac-ode" / "checkpoints" / "warm-start")
    b = checkpoint_arrays(ck / "warm-start")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert cli.main(["finetune", *BASE, "--run-dir", str(resumed)]) == 0  # finds warm-start
    assert len(list((resumed / "methods" / "sac-ode" / "episodes").glob("finetune-*"))) == 2


def test_sac_ode_needs_ode_data():
    with pytest.raises(ValueError, match="--method sac-ode warm-starts on the ODE datasets"):
        RunConfig(method="sac-ode", buffer=BufferConfig(sim_tracks=("alder",), ode_tracks=()))


def test_table_13_rows_both_run(tmp_path):
    from pia.experiments.definitions import EXPERIMENTS
    from pia.experiments.plan import make_plan

    plan = make_plan(EXPERIMENTS["sac-ode"], tmp_path, seeds=1)
    assert [r.label for r in plan.rows] == ["SAC scratch", "SAC + ODE"]
    (cell,) = [c for c in plan.cells if c.kind == "run" and c.row == "SAC + ODE"]
    argv = list(cell.argv)
    assert argv[argv.index("--method") + 1] == "sac-ode" and "--reuse-pretrained" not in argv
    assert cell.needs and all("/ode-" in n for n in cell.needs), cell.needs
