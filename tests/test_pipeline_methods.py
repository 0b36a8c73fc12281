"""Issue 15: the methods of Table 7 on one pipeline (`--method`), each resumable after an
interruption, all on one run directory's datasets, task and starts, one report row each."""

import dataclasses
import json
import shutil

import numpy as np
import pytest

import cli
from pia.pipeline import finetune as finetune_mod
from pia.pipeline import iql_stage
from pia.pipeline.config import BufferConfig, RunConfig
from pia.pipeline.rundir import RunDir


@pytest.fixture(scope="module")
def smoke_buffer(tmp_path_factory):
    """One smoke run directory with its buffer built (target-alder + ode-redwood)."""
    run_dir = tmp_path_factory.mktemp("buffer") / "run"
    assert cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(run_dir)]) == 0
    return run_dir


def _copy(src, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def _lines(run_dir, stage, method):
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [r for r in rows if r.get("stage") == stage and r.get("method") == method]


def _smoke():
    from pia.commands.pipeline import builtin_presets

    return builtin_presets()["smoke"]


# --- configuration ----------------------------------------------------------------------


def test_target_only_methods_need_target_data_and_drop_the_ode_tracks():
    from pia.pipeline.buffer import offline_sources, track_vocab

    with pytest.raises(ValueError, match="--method fowm trains on the target-simulator"):
        RunConfig(method="fowm", buffer=BufferConfig(ode_tracks=("oval",)))
    cfg = dataclasses.replace(_smoke(), buffer=BufferConfig(sim_tracks=("alder",),
                              ode_tracks=("oval",)))  # fmt: skip
    assert track_vocab(cfg) == ["alder", "oval", "redwood"]
    assert offline_sources(cfg) == ("ode", "target")
    for method in ("pia-ac", "fowm", "iql"):
        other = dataclasses.replace(cfg, method=method)
        assert track_vocab(other) == ["alder", "redwood"], method  # as ode_tracks empty
        assert offline_sources(other) == ("target",)
    no_ode = dataclasses.replace(cfg, buffer=dataclasses.replace(cfg.buffer, ode_tracks=()))
    assert track_vocab(dataclasses.replace(cfg, method="pia-ac")) == track_vocab(no_ode)


def test_fowm_horizon_bounds_the_episode_caps():
    cfg = _smoke()
    with pytest.raises(ValueError, match="horizon 5 of --fowm.preset 'paper'"):
        dataclasses.replace(cfg, method="fowm", fowm=dataclasses.replace(
            cfg.fowm, preset="paper"), finetune=dataclasses.replace(
            cfg.finetune, max_episode_steps=4))  # fmt: skip
    dataclasses.replace(
        cfg, method="sac", finetune=dataclasses.replace(cfg.finetune, max_episode_steps=2)
    )  # fmt: skip  (no sequence model: no horizon)


def test_method_sections_reach_their_agent_configs():
    cfg = _smoke()
    fcfg = cfg.fowm.config(num_tracks=3, num_sources=2)
    for f in dataclasses.fields(cfg.fowm):
        if f.name not in ("preset", "steps"):
            assert getattr(fcfg, f.name) == getattr(cfg.fowm, f.name), f.name
    assert (fcfg.num_q, fcfg.num_tracks) == (3, 3)  # the tiny preset's ensemble
    icfg = cfg.iql.config()
    assert (icfg.batch_size, icfg.gamma, icfg.num_updates, icfg.hidden) == (32, 0.97, 100, (16,))
    scfg = cfg.sac.config()
    assert (scfg.batch_size, scfg.start_steps, scfg.q_hidden) == (32, 50, (16,))
    paper = RunConfig()
    assert paper.iql.config().num_updates == 3_000_000  # Table 16
    assert paper.fowm.config(1, 2).batch_size == 1024  # Table 17


def test_every_method_shares_the_run_directory_but_not_other_flags(tmp_path):
    run = RunDir(tmp_path / "r")
    cfg = _smoke()
    run.prepare(cfg)
    assert "method" not in json.loads(run.config_path.read_text())
    RunDir(run.root, "fowm").check(dataclasses.replace(cfg, method="fowm"))  # accepted
    other = dataclasses.replace(cfg, method="fowm", fowm=dataclasses.replace(cfg.fowm, steps=7))
    with pytest.raises(ValueError, match=r"fowm.steps: 40 -> 7"):
        RunDir(run.root, "fowm").check(other)
    assert RunDir(run.root, "iql").checkpoints == run.root / "methods" / "iql" / "checkpoints"
    assert run.checkpoints == run.root / "checkpoints"  # PIA-MBRL-ODE keeps its layout


def test_offline_methods_row_shows_what_table_7_shows():
    from pia.pipeline.report import table_rows

    metrics = {"best_lap_s": 61.0, "best_reward": 12.5, "failures": 3, "crashes": 3,
               "low_speed": 0, "episodes_to_first_success": 1,
               "miles_per_failure": 0.2}  # fmt: skip
    assert table_rows("IQL", metrics, offline=True) == ["IQL", "61.00", "12.50"] + ["–"] * 5
    assert table_rows("FOWM", metrics)[3:5] == ["1", "3"]


# --- each method end to end, interrupted and resumed ----------------------------------------


@pytest.mark.slow  # a FOWM smoke run with interrupts (~30 s); CI time
def test_fowm_pretrains_on_target_data_and_finetunes_like_stage_c(
    smoke_buffer, tmp_path, monkeypatch, interrupt
):
    from pia.fowm import agent
    from pia.pipeline import pretrain as pretrain_mod
    from pia.store import Dataset

    seen, real = [], pretrain_mod.offline_sampler

    def spy(datasets, cfg, adapter):  # what stage B actually trains on
        seen.append((adapter.name, sorted(d.meta.source_id for d in datasets)))
        return real(datasets, cfg, adapter)

    monkeypatch.setattr(pretrain_mod, "offline_sampler", spy)
    run_dir = _copy(smoke_buffer, tmp_path)
    args = ["--preset", "smoke", "--run-dir", str(run_dir), "--method", "fowm"]
    restore = interrupt(agent, "update", 25)  # after the checkpoint at 20
    with pytest.raises(KeyboardInterrupt):
        cli.main(["pretrain", *args])
    restore()
    assert cli.main(["pretrain", *args]) == 0
    assert [m["step"] for m in _lines(run_dir, "pretrain", "fowm")] == [0, 10, 20, 30, 40]
    assert seen == [("fowm", ["target"])] * 2
    restore = interrupt(finetune_mod, "run_episode", 2)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["finetune", *args])
    restore()
    mdir = run_dir / "methods" / "fowm"
    first = (mdir / "episodes" / "finetune-0000.json").read_text()
    assert cli.main(["run", *args]) == 0
    assert (mdir / "episodes" / "finetune-0000.json").read_text() == first
    assert Dataset.open(mdir / "datasets" / "online-redwood").num_episodes == 2
    assert not (run_dir / "checkpoints").exists()  # PIA's layout untouched
    meta = json.loads((mdir / "checkpoints" / "finetune-latest.json").read_text())
    assert meta["format"].startswith("pia.fowm") and meta["episodes_done"] == 2
    assert meta["track_vocab"] == ["alder", "redwood"]
    # 50/50 batches on the target-simulator data and B_online: 0.2 updates per step
    tune = [m for m in _lines(run_dir, "finetune", "fowm") if "fowm/wm_loss" in m]
    assert len(tune) == 2 and all(np.isfinite(m["fowm/wm_loss"]) for m in tune)
    table = (run_dir / "report" / "appendix_e.md").read_text()
    assert "| FOWM (smoke, redwood, optimal) |" in table and "PIA-MBRL-ODE" not in table


def test_each_method_opens_the_datasets_of_its_sources(smoke_buffer):
    from pia.pipeline.buffer import offline_sources, open_offline

    run = RunDir(smoke_buffer)
    for method, sources in (("pia", ["ode", "target"]), ("pia-ac", ["target"]),
                            ("fowm", ["target"]), ("iql", ["target"]),
                            ("sac-ode", ["ode"])):  # fmt: skip
        cfg = dataclasses.replace(_smoke(), method=method)
        opened = open_offline(run, cfg.seed, offline_sources(cfg))
        assert sorted(d.meta.source_id for d in opened) == sources, method
    with pytest.raises(ValueError, match="holds no dataset with source id in \\['x'\\]"):
        open_offline(run, 0, ("x",))


@pytest.mark.slow  # interrupt/resume; the report test runs the method end to end
def test_iql_pretrains_offline_and_evaluates_without_finetuning(smoke_buffer, tmp_path,
                                                                interrupt):  # fmt: skip
    from pia.iql import agent

    run_dir = _copy(smoke_buffer, tmp_path)
    args = ["--preset", "smoke", "--run-dir", str(run_dir), "--method", "iql"]
    restore = interrupt(agent, "update", 65)  # after the checkpoint at 60
    with pytest.raises(KeyboardInterrupt):
        cli.main(["pretrain", *args])
    restore()
    restore = interrupt(iql_stage, "policy_episode", 2)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["run", *args])
    restore()
    steps = [m["step"] for m in _lines(run_dir, "pretrain", "iql")]
    assert steps == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100], steps
    mdir = run_dir / "methods" / "iql"
    first = (mdir / "episodes" / "eval-0000.json").read_text()
    assert not (mdir / "episodes" / "eval-0001.json").exists()
    assert cli.main(["run", *args]) == 0
    assert (mdir / "episodes" / "eval-0000.json").read_text() == first
    assert len(list((mdir / "episodes").glob("*.json"))) == 2
    note = json.loads((mdir / "finetune.json").read_text())
    assert note["finetuning"] is False and "offline setting" in note["reason"]
    assert not (mdir / "datasets").exists()  # no online data: nothing was finetuned
    # the evaluation drives the finetuning episodes' starts, as the baseline rows do
    from pia.pipeline.finetune import episode_seed, make_env

    cfg = _smoke()
    state, icfg = agent.load(mdir / "checkpoints" / "pretrained")
    again = iql_stage.policy_episode(
        make_env(cfg),
        lambda o: np.asarray(agent.act(state, icfg, o[None])[1], np.float32)[0],
        episode_seed(cfg, 1),
    )
    assert again == {k: v for k, v in json.loads(
        (mdir / "episodes" / "eval-0001.json").read_text()).items() if k != "episode"}  # fmt: skip
    table = (run_dir / "report" / "appendix_e.md").read_text()
    assert "| IQL (smoke, redwood, optimal) | Fail |" in table


def _sac_state(run_dir):
    from pia import checkpoint

    path = run_dir / "methods" / "sac" / "checkpoints" / "sac-latest"
    return checkpoint.load_meta(path), np.load(path.with_suffix(".npz"))


@pytest.mark.slow  # interrupt/resume; the report test runs the method end to end
def test_sac_scratch_trains_online_and_resumes_exactly(tmp_path, interrupt):
    """No buffer, no pretraining; an interruption inside episode 2 resumes to the state an
    uninterrupted run reaches (same updates, replay and RNG)."""
    from pia.sac import agent

    straight, resumed = tmp_path / "a", tmp_path / "b"
    base = ["--preset", "smoke", "--method", "sac"]
    assert cli.main(["run", *base, "--run-dir", str(straight)]) == 0
    assert not (straight / "buffer.json").exists() and not (straight / "datasets").exists()
    restore = interrupt(agent, "update", 100)  # episode 2 (updates from step 50)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["run", *base, "--run-dir", str(resumed)])
    restore()
    meta, _ = _sac_state(resumed)
    episodes = resumed / "methods" / "sac" / "episodes"
    first = json.loads((episodes / "finetune-0000.json").read_text())
    assert meta["episodes_done"] == 1 and meta["env_steps"] == first["episode_steps"]
    assert cli.main(["finetune", *base, "--run-dir", str(resumed)]) == 0
    (m_a, arr_a), (m_b, arr_b) = _sac_state(straight), _sac_state(resumed)
    steps = sum(json.loads(p.read_text())["episode_steps"] for p in episodes.glob("*.json"))
    assert m_a["env_steps"] == m_b["env_steps"] == steps and m_a["episodes_done"] == 2
    assert m_b["numpy_rng"] == m_a["numpy_rng"]
    assert sorted(arr_a.files) == sorted(arr_b.files)
    for name in arr_a.files:
        np.testing.assert_array_equal(arr_a[name], arr_b[name], err_msg=name)
    eps = sorted((resumed / "methods" / "sac" / "episodes").glob("finetune-*.json"))
    assert len(eps) == 2
    table = (straight / "report" / "appendix_e.md").read_text()
    assert "| SAC scratch (smoke, redwood, optimal) |" in table
    assert "random policy (same task)" in table and "reference driver (same task)" in table


def test_report_has_one_row_per_method_in_table_7_order(smoke_buffer, tmp_path):
    run_dir = _copy(smoke_buffer, tmp_path)
    base = ["--preset", "smoke", "--run-dir", str(run_dir)]
    for method in ("sac", "iql"):  # run in the other order than the table's
        assert cli.main(["run", *base, "--method", method]) == 0
    assert cli.main(["report", "--run-dir", str(run_dir), "--no-plots"]) == 0
    lines = (run_dir / "report" / "appendix_e.md").read_text().splitlines()
    rows = [r for r in lines[2:] if r.startswith("|")]  # the table; notes follow it
    names = [r.split(" | ")[0].lstrip("| ").split(" (")[0] for r in rows]
    assert names == ["IQL", "SAC scratch", "random policy", "reference driver"], names
    assert lines[len(rows) + 3].startswith("Note: the reference driver times no lap")
    blob = json.loads((run_dir / "report" / "methods.json").read_text())
    assert blob["IQL (smoke, redwood, optimal)"]["method"] == "iql"
    assert blob["SAC scratch (smoke, redwood, optimal)"]["episodes"] == 2
