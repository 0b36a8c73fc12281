"""Experiments as data -> cells: shared datasets, shared identical rows, unavailable rows
and bad flags refused before any work (pia.experiments.definitions, methods, plan)."""

from dataclasses import replace
from pathlib import Path

import pytest

import cli
from pia.experiments import methods
from pia.experiments.definitions import EXPERIMENTS
from pia.experiments.methods import MethodUnavailable, method_command
from pia.experiments.plan import make_plan


def test_method_command_maps_pia_and_refuses_missing_baselines(monkeypatch):
    assert method_command("pia") == ["run"] and method_command("pia-ac") == ["run"]
    # the baselines are choices of `cli.py run --method` (RunConfig.method) since issue 15
    for name in ("fowm", "iql", "sac"):
        assert method_command(name) == ["run", "--method", name]
    with pytest.raises(MethodUnavailable, match="unknown"):
        method_command("dreamer")
    monkeypatch.setattr(methods, "_run_methods", lambda: None)  # a run without the field
    with pytest.raises(MethodUnavailable, match="'fowm'.*no --method flag"):
        method_command("fowm")
    monkeypatch.setattr(methods, "_run_methods", lambda: ("pia", "fowm"))
    assert method_command("fowm") == ["run", "--method", "fowm"]
    with pytest.raises(MethodUnavailable, match="accepts"):
        method_command("iql")


def test_tiny_plan_shares_nothing_across_seeds_and_names_its_datasets(tmp_path):
    plan = make_plan(EXPERIMENTS["tiny"], tmp_path)
    kinds = [c.kind for c in plan.cells]
    assert kinds == ["dataset"] * 4 + ["run"] * 2  # (alder sim, redwood ODE) x 2 seeds
    run0 = next(c for c in plan.cells if c.kind == "run" and c.seed == 0)
    assert run0.argv[0] == "run" and "--buffer.datasets" in run0.argv
    for need in run0.needs:
        assert plan.cell(need).seed == 0
        assert str(tmp_path / need / "datasets") in " ".join(run0.argv)
    seeds = [c.argv[c.argv.index("--seed") + 1] for c in plan.cells if c.kind == "dataset"]
    assert len(set(seeds)) == 4  # one stream per (dataset, seed)
    assert not tmp_path.joinpath("cells").exists()  # planning writes nothing


def test_rows_share_datasets_and_identical_rows_share_cells(tmp_path):
    rq1 = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia", "pia-ac"), seeds=1)
    datasets = [c for c in rq1.cells if c.kind == "dataset"]
    assert len(datasets) == 6 + 3  # 6T simulator datasets + ODE of the 3 test tracks
    pia_ac = rq1.run_cells("PIA-MBRL-AC", "sequoia")[0]
    pia = rq1.run_cells("PIA-MBRL-ODE", "sequoia")[0]
    assert set(pia_ac.needs) < set(pia.needs)  # the AC datasets are generated once
    # the same command in two experiments is one run directory: Table 12's 100 % row is
    # Table 7's PIA-MBRL-ODE on the SIL stand-in
    frac = make_plan(EXPERIMENTS["fraction"], tmp_path, seeds=1)
    assert frac.run_cells("100% ODE", "sequoia")[0].id == pia.id
    assert frac.run_cells("0% ODE", "sequoia")[0].id == pia_ac.id
    quarter = frac.run_cells("25% ODE", "sequoia")[0]
    assert quarter.id != pia.id and any(a.endswith(":0.25") for a in quarter.argv)


def test_unavailable_rows_stop_before_any_work_or_are_left_out(tmp_path, monkeypatch):
    # every rq1 method runs since `--method` landed (issue 15)
    rq1 = make_plan(EXPERIMENTS["rq1"], tmp_path, seeds=1)
    used = {c.argv[c.argv.index("--method") + 1] for c in rq1.cells if "--method" in c.argv}
    assert used == {"fowm", "iql", "sac"}, used
    plan = make_plan(EXPERIMENTS["ablations"], tmp_path, seeds=1)  # every row of Table 10
    labels = ["No ODE (AC)", "ODE G only", "ODE D only", "ODE G+D", "W/o sub-task id",
              "W/o uncertainty"]  # fmt: skip
    assert [r.label for r in plan.rows] == labels
    for row, flag, value in (("W/o uncertainty", "--agent.uncertainty", "none"),
                             ("ODE G only", "--buffer.ode_signal", "geometry"),
                             ("ODE D only", "--buffer.ode_signal", "dynamics")):  # fmt: skip
        ablated = plan.run_cells(row, "sequoia")[0].argv
        assert ablated[ablated.index(flag) + 1] == value
    # Table 9's SCRATCH runs since `--method tdmpc2-scratch`: every row of the table plans
    synthetic = make_plan(EXPERIMENTS["synthetic"], tmp_path, seeds=1)
    assert [r.label for r in synthetic.rows][0] == "SCRATCH" and len(synthetic.rows) == 5
    assert not any("left out" in n for n in synthetic.notes)
    # every row of every table runs now; a row marked unavailable still stops before work
    assert not [r.label for e in EXPERIMENTS.values() for r in e.rows if r.unavailable]
    sac_ode = EXPERIMENTS["sac-ode"]
    gone = replace(sac_ode.rows[1], unavailable="not in this build")
    exp = replace(sac_ode, rows=(sac_ode.rows[0], gone))
    with pytest.raises(MethodUnavailable, match="SAC \\+ ODE.*not in this build"):
        make_plan(exp, tmp_path)
    left = make_plan(exp, tmp_path, seeds=1, skip_unavailable=True)
    assert [r.label for r in left.rows] == ["SAC scratch"]  # the unavailable row left out
    assert sum("left out" in n for n in left.notes) == 1
    monkeypatch.setitem(EXPERIMENTS, "sac-ode", exp)
    code = cli.main(["experiment", "sac-ode", "--root", str(tmp_path / "r")])
    assert code == 2 and not (tmp_path / "r").exists()


def test_every_experiment_plans(tmp_path, monkeypatch):
    monkeypatch.delenv("PIA_TRACKS_DIR", raising=False)
    for name, exp in EXPERIMENTS.items():
        plan = make_plan(exp, tmp_path, seeds=1)
        assert plan.cells, name
    rq1 = make_plan(EXPERIMENTS["rq1"], tmp_path, seeds=1, skip_unavailable=True)
    assert [t.name for t in rq1.tasks] == ["oval", "redwood", "sequoia"]
    assert any("PIA_TRACKS_DIR" in n for n in rq1.notes)  # real circuits left out, said so
    scaling = make_plan(EXPERIMENTS["scaling"], tmp_path, seeds=1)
    assert len(scaling.run_cells("12 tracks", "oval")[0].needs) == 12
    assert len({c.id for c in scaling.cells if c.kind == "dataset"}) == 12  # nested splits
    simple = make_plan(EXPERIMENTS["simplified"], tmp_path, seeds=1)
    assert any("--buffer.ode_dynamics" in c.argv and "ode_simplified" in c.argv
               for c in simple.cells if c.kind == "dataset")  # fmt: skip


def test_bad_flags_and_seeds_are_refused_naming_them(tmp_path):
    bad = replace(EXPERIMENTS["tiny"], flags=("--pretrain.steps", "-3"))
    with pytest.raises(ValueError, match="--pretrain.steps -3"):
        make_plan(bad, tmp_path)
    with pytest.raises(ValueError, match="--seeds 0"):
        make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=0)
    with pytest.raises(ValueError, match="--methods"):
        make_plan(EXPERIMENTS["tiny"], tmp_path, methods=("fowm",))
    with pytest.raises(ValueError, match="--preset 'huge'"):
        make_plan(EXPERIMENTS["tiny"], tmp_path, preset="huge")


def test_run_cells_reference_both_datasets_of_the_sac_plus_driver_generator(tmp_path):
    """A preset with `buffer.generator sac+driver` (default) makes two datasets per dataset
    cell; every run cell lists both, and the SAC-only generator one."""
    for flags, per_cell in (((), 2), (("--buffer.generator", "sac"), 1)):
        exp = replace(EXPERIMENTS["tiny"], flags=flags)
        plan = make_plan(exp, tmp_path / str(per_cell), preset="default")
        run0 = next(c for c in plan.cells if c.kind == "run" and c.seed == 0)
        start = run0.argv.index("--buffer.datasets") + 1
        entries = [a for a in run0.argv[start:] if "/datasets/" in a]
        assert len(entries) == per_cell * len(run0.needs)
        assert sum(e.endswith("-driver") for e in entries) == (per_cell - 1) * len(run0.needs)


def test_one_pretraining_per_row_seed_and_track_slots(tmp_path):
    """PIA-MBRL-ODE has every held-out track as a slot of its ODE data: the oval's cell
    pretrains and the other tasks' cells take its stage B (`--reuse-pretrained`, run after
    it); PIA-MBRL-AC gains the held-out track as a new slot, so each of its tasks pretrains;
    SAC has no stage B. The flag does not change a cell's identity."""
    rq1 = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia", "pia-ac", "sac"), seeds=2)
    for seed in (0, 1):
        pia = {t: next(c for c in rq1.run_cells("PIA-MBRL-ODE", t) if c.seed == seed)
               for t in ("oval", "redwood", "sequoia")}  # fmt: skip
        assert pia["oval"].after == () and "--reuse-pretrained" not in pia["oval"].argv
        for task in ("redwood", "sequoia"):
            cell = pia[task]
            assert cell.after == (pia["oval"].id,)
            assert cell.argv[cell.argv.index("--reuse-pretrained") + 1] == str(
                tmp_path / pia["oval"].id
            )
    for row in ("PIA-MBRL-AC", "SAC scratch"):
        for task in ("oval", "redwood"):
            assert all(c.after == () for c in rq1.run_cells(row, task))
    alone = make_plan(EXPERIMENTS["fraction"], tmp_path, seeds=1)  # sequoia only: no owner
    same = alone.run_cells("100% ODE", "sequoia")[0]
    assert same.after == () and same.id == rq1.run_cells("PIA-MBRL-ODE", "sequoia")[0].id
    assert order_ok(rq1)


def order_ok(plan) -> bool:
    """Every cell comes after the cells it takes stage B from (the sequential order)."""
    place = {c.id: k for k, c in enumerate(plan.cells)}
    return all(place[a] < place[c.id] for c in plan.cells for a in c.after)


def test_run_cells_read_stage_c_episodes_where_their_method_keeps_them(tmp_path):
    """PIA-MBRL's episodes are RUN/episodes, a baseline's RUN/methods/<method>/episodes:
    the tables must read each from its own place (an empty read would show 'Fail')."""
    import json

    plan = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia", "sac", "fowm"), seeds=1,
                     tasks=("oval",))  # fmt: skip
    for row, method, sub in (("PIA-MBRL-ODE", "pia", "episodes"),
                             ("SAC scratch", "sac", "methods/sac/episodes"),
                             ("FOWM", "fowm", "methods/fowm/episodes")):  # fmt: skip
        cell = plan.run_cells(row, "oval")[0]
        assert cell.method == method
        (cell.run_dir / sub).mkdir(parents=True)
        (cell.run_dir / sub / "finetune-0000.json").write_text(json.dumps({"episode": 0}))
        assert cell.episodes() == [{"episode": 0}]


def test_grip_experiment_generates_its_own_ode_datasets_once(tmp_path):
    """Issue 19's comparison: the grip family's and the identified car's ODE datasets are
    datasets of their own (flags in the build-buffer command, named -grip / -sysid), shared
    by the cells that use them; the target-simulator datasets are everyone's; the identified
    car's file is passed absolute."""
    plan = make_plan(EXPERIMENTS["grip"], tmp_path, seeds=1, preset="default")
    ds = [c for c in plan.cells if c.kind == "dataset"]
    grip = [c for c in ds if "-grip-" in c.id]
    sysid = [c for c in ds if "-sysid-" in c.id]
    nominal = [c for c in ds if c.id.startswith("datasets/ode-") and c not in grip + sysid]
    assert len(grip) == len(sysid) == len(nominal) == 3  # the ODE of the 3 test tracks
    assert all("--buffer.ode_grip_range" in c.argv for c in grip)
    files = [c.argv[c.argv.index("--buffer.ode_params") + 1] for c in sysid]
    assert all(Path(f).is_absolute() and Path(f).exists() for f in files)
    fam = plan.run_cells("ODE grip family", "sequoia-dusty")[0]
    assert {n for n in fam.needs if "-grip-" in n} == {c.id for c in grip}
    assert not any(n in fam.needs for n in (c.id for c in nominal))
    targets = {c.id for c in ds if c.id.startswith("datasets/target-")}
    assert targets <= set(fam.needs) and targets <= set(
        plan.run_cells("PIA-MBRL-AC", "sequoia")[0].needs
    )
    # one stage B per row and seed: the dusty cell pretrains, green and optimal take it
    green = plan.run_cells("ODE grip family", "sequoia-green")[0]
    assert green.after == (fam.id,)
    # the oval, where agents lap at this scale, on all three surfaces: the same stage B too
    for task in ("oval", "oval-dusty", "oval-green"):
        assert plan.run_cells("ODE grip family", task)[0].after == (fam.id,), task


def test_stage_b_command_leaves_out_what_pretraining_does_not_read():
    from pia.experiments.plan import pretraining_argv

    argv = ["run", "--preset", "default", "--finetune.track", "oval", "--finetune.surface",
            "dusty", "--buffer.datasets", "/a", "/b", "--agent.uncertainty", "none",
            "--agent.num_samples", "64", "--agent.discount", "0.9", "--run-dir", "/r",
            "--seed", "1", "--reuse-pretrained", "/o"]  # fmt: skip
    assert pretraining_argv(argv) == ("run", "--preset", "default", "--buffer.datasets", "/a",
                                      "/b", "--agent.discount", "0.9", "--seed", "1")  # fmt: skip


def _finish(cell) -> None:
    """Mark a run cell finished as the runner does (its cell.json with its command)."""
    import json

    cell.run_dir.mkdir(parents=True, exist_ok=True)
    (cell.run_dir / "cell.json").write_text(json.dumps({"id": cell.id, "argv": list(cell.argv)}))


def test_cells_of_another_experiment_lend_their_stage_b(tmp_path):
    """Table 10's 'ODE G+D' and 'W/o uncertainty' (a planning switch) pretrain as rq1's
    PIA-MBRL-ODE of the same seed: once that cell has finished in the same root, they take
    its stage B (nothing to wait for); 'W/o sub-task id' reads other inputs and pretrains;
    PIA-MBRL-AC on the oval gives no stage B to PIA-MBRL-AC on sequoia (another slot)."""
    rq1 = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia", "pia-ac"), seeds=2,
                    tasks=("oval",))  # fmt: skip
    ablations = dict(methods=("pia", "pia-ac"), seeds=2, skip_unavailable=True)
    before = make_plan(EXPERIMENTS["ablations"], tmp_path, **ablations)
    gd = {c.seed: c for c in before.run_cells("ODE G+D", "sequoia")}
    assert all("--reuse-pretrained" not in c.argv for c in gd.values())
    done = {c.seed: c for c in rq1.run_cells("PIA-MBRL-ODE", "oval")}
    _finish(done[0])
    for c in rq1.run_cells("PIA-MBRL-AC", "oval"):
        _finish(c)
    plan = make_plan(EXPERIMENTS["ablations"], tmp_path, **ablations)

    def reused(row, seed):
        c = next(c for c in plan.run_cells(row, "sequoia") if c.seed == seed)
        src = (
            c.argv[c.argv.index("--reuse-pretrained") + 1]
            if "--reuse-pretrained" in c.argv
            else None
        )
        return src, c.after

    assert reused("ODE G+D", 0) == (str(done[0].run_dir), ())
    assert reused("W/o uncertainty", 0) == (str(done[0].run_dir), ())
    assert reused("ODE G+D", 1) == (None, ())  # rq1's seed 1 not finished: its own stage B
    assert reused("W/o uncertainty", 1) == (str(gd[1].run_dir), (gd[1].id,))  # in the plan
    assert reused("W/o sub-task id", 0) == (None, ())
    assert reused("No ODE (AC)", 0) == (None, ())
    assert {c.id for c in plan.cells} == {c.id for c in before.cells}  # identities unchanged
    assert order_ok(plan)
    # a finished cell keeps its own stage B (rq1 replanned: no reuse added to the done oval)
    again = make_plan(EXPERIMENTS["rq1"], tmp_path, methods=("pia",), seeds=2, tasks=("oval",))
    assert all("--reuse-pretrained" not in c.argv for c in again.run_cells("PIA-MBRL-ODE", "oval"))


def test_tasks_get_an_episode_cap_that_lets_a_lap_be_timed(tmp_path):
    """The reference driver's lap from rest takes 101.6 s on redwood and 118.5 s on sequoia
    (target simulator): the default preset's 100 s is raised to MIN_EPISODE_S there, the oval
    keeps it, and a preset with longer episodes (paper: 600 s) is left alone."""
    from pia.track import MIN_EPISODE_S

    def caps(preset):
        plan = make_plan(EXPERIMENTS["rq1"], tmp_path, preset=preset, methods=("pia",), seeds=1)
        out = {}
        for c in (c for c in plan.cells if c.kind == "run"):
            a = c.argv
            flag = "--finetune.max_episode_steps"
            out[c.task] = int(a[a.index(flag) + 1]) if flag in a else None
        return out

    assert caps("default") == {"oval": None, "redwood": 3750, "sequoia": 4500}
    assert MIN_EPISODE_S == {"redwood": 150.0, "sequoia": 180.0}
    assert caps("paper") == {"oval": None, "redwood": None, "sequoia": None}
    tiny = make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=1)  # its own flags: 30 steps
    run = next(c for c in tiny.cells if c.kind == "run").argv
    assert run[run.index("--finetune.max_episode_steps") + 1] == "30"


def test_a_longer_episode_cap_takes_the_finished_cells_stage_b(tmp_path):
    """rq1's redwood cells finished with 100 s episodes; with the longer cap they are new
    cells whose stage B (which does not read finetune.*) is taken from the finished ones,
    PIA-MBRL-AC's too (method 'pia' on the command line, 'pia-ac' as a row)."""
    rq1 = EXPERIMENTS["rq1"]
    short = replace(rq1, tasks=tuple(replace(t, min_episode_s=0.0) for t in rq1.tasks))
    kw = dict(methods=("pia-ac", "fowm"), seeds=1, tasks=("redwood",), preset="default")
    old = make_plan(short, tmp_path, **kw)
    for c in (c for c in old.cells if c.kind == "run"):
        _finish(c)
    new = make_plan(rq1, tmp_path, **kw)
    for row in ("PIA-MBRL-AC", "FOWM"):
        (before,), (after,) = old.run_cells(row, "redwood"), new.run_cells(row, "redwood")
        assert before.id != after.id
        assert after.argv[after.argv.index("--reuse-pretrained") + 1] == str(before.run_dir)
        assert after.after == ()


def test_preset_episodes_plans_the_cells_without_the_floor(tmp_path, capsys):
    """`--preset-episodes`: the plan of the first rounds (100 s on redwood), under its own
    name, so its tables do not overwrite the floor's."""
    argv = ["experiment", "rq1", "--preset", "default", "--methods", "pia", "--tasks",
            "redwood", "--seeds", "1", "--root", str(tmp_path), "--status"]  # fmt: skip
    assert cli.main([*argv, "--preset-episodes"]) == 0
    assert "experiment rq1-preset-episodes" in capsys.readouterr().out
    assert cli.main(argv) == 0
    capsys.readouterr()
    rq1 = EXPERIMENTS["rq1"]
    short = replace(rq1, tasks=tuple(replace(t, min_episode_s=0.0) for t in rq1.tasks))
    kw = dict(methods=("pia",), seeds=1, tasks=("redwood",), preset="default")
    (old,), (new,) = (make_plan(e, tmp_path, **kw).run_cells("PIA-MBRL-ODE", "redwood")
                      for e in (short, rq1))  # fmt: skip
    assert "--finetune.max_episode_steps" not in old.argv and old.id != new.id


def test_rows_filter_by_label(tmp_path):
    plan = make_plan(EXPERIMENTS["ablations"], tmp_path, seeds=1,
                     rows=("W/o uncertainty", "ODE G+D"))  # fmt: skip
    assert [r.label for r in plan.rows] == ["ODE G+D", "W/o uncertainty"]  # table order
    with pytest.raises(ValueError, match=r"--rows \['W/o brakes'\]: not in experiment"):
        make_plan(EXPERIMENTS["ablations"], tmp_path, rows=("W/o brakes",))
    argv = ["experiment", "ablations", "--rows", "ODE G+D", "--seeds", "1", "--status",
            "--root", str(tmp_path)]  # fmt: skip
    assert cli.main(argv) == 0


def test_a_root_made_by_another_configuration_of_the_same_command_is_refused(tmp_path):
    """Cell ids hash the command, not what its preset resolves to: a cell made before a
    preset changed (issue 14's model widths) must not count as done under the new preset.
    The plan refuses the root before any work, naming the cell and the key, and leaves the
    cell as it is; a cell made by the same configuration passes."""
    import json

    from pia.experiments.plan import validate_argv

    plan = make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=1)
    run0 = next(c for c in plan.cells if c.kind == "run")
    run0.run_dir.mkdir(parents=True)
    blob = validate_argv(run0.argv, "test").experiment_dict()
    (run0.run_dir / "config.json").write_text(json.dumps(blob))
    make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=1)  # the same configuration: fine
    blob["agent"]["preset"] = "cpu"
    text = json.dumps(blob)
    (run0.run_dir / "config.json").write_text(text)
    with pytest.raises(ValueError, match=rf"1 cell\(s\).*{run0.id}.*agent.preset: 'cpu' -> 'tiny'"):
        make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=1)
    (run0.run_dir / "cell.json").write_text(json.dumps({"code_commit": "abc123"}))
    with pytest.raises(ValueError, match="made by commit abc123"):
        make_plan(EXPERIMENTS["tiny"], tmp_path, seeds=1)
    assert (run0.run_dir / "config.json").read_text() == text
