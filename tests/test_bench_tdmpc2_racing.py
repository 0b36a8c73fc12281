"""bench/tdmpc2_racing.py's `--plan FIELD=VALUE` (planning fields parsed as numbers, bad
items refused naming the item), `--dynamics` (the task moved to that source) and `--track`
(another track of the run, its track slots unchanged)."""

from __future__ import annotations

import dataclasses

import pytest
from bench_scripts import load_bench

from pia.tdmpc2.config import TDMPC2Config


def test_plan_field_parses_ints_and_floats():
    m = load_bench("tdmpc2_racing")
    assert m._plan_field("temperature=0.05") == ("temperature", 0.05)
    assert m._plan_field("num_elites=64") == ("num_elites", 64)
    assert isinstance(m._plan_field("num_elites=64")[1], int)
    assert m._plan_field("min_std=1e-3") == ("min_std", 1e-3)
    assert isinstance(m._plan_field("temperature=5")[1], float)  # as the config types it


@pytest.mark.parametrize(
    "item",
    ["temperature", "discount=0.9", "temperature=fast", "temperature=nan", "=1", "num_elites=6.5"],
)
def test_plan_field_refuses_bad_items_by_name(item):
    m = load_bench("tdmpc2_racing")
    with pytest.raises(SystemExit, match="--plan"):
        m._plan_field(item)


def test_plan_fields_are_config_fields():
    m = load_bench("tdmpc2_racing")
    fields = TDMPC2Config.__dataclass_fields__
    assert all(name in fields for name in m.PLAN_FIELDS)


def test_dynamics_flag_moves_the_task_to_that_source_and_refuses_unknown_names():
    from pia.commands.pipeline import builtin_presets
    from pia.pipeline.finetune import source_name

    bench = load_bench("tdmpc2_racing")
    cfg = builtin_presets()["mini"]
    assert source_name(cfg) == "target"
    ode = bench.with_dynamics(cfg, "ode")
    assert ode.finetune.dynamics == "ode" and source_name(ode) == "ode"
    assert ode.finetune.track == cfg.finetune.track and ode.agent == cfg.agent
    with pytest.raises(SystemExit, match="--dynamics 'warp'"):
        bench.with_dynamics(cfg, "warp")


def test_track_flag_drives_a_training_track_and_refuses_tracks_outside_the_run():
    from pia.commands.pipeline import builtin_presets
    from pia.pipeline.buffer import track_vocab
    from pia.pipeline.finetune import task_ids

    bench = load_bench("tdmpc2_racing")
    cfg = builtin_presets()["mini"]
    train = cfg.buffer.sim_tracks[0]
    moved = bench.with_track(cfg, train)
    assert moved.finetune.track == train and moved.finetune.dynamics == cfg.finetune.dynamics
    assert task_ids(moved)[0] == track_vocab(cfg).index(train) != task_ids(cfg)[0]
    with pytest.raises(SystemExit, match="--track 'sequoia': the agent's track slots would"):
        bench.with_track(cfg, "sequoia")
    alone = dataclasses.replace(
        cfg, buffer=dataclasses.replace(cfg.buffer, ode_tracks=("redwood",))
    )
    with pytest.raises(SystemExit, match=r"--track 'alder'.*'oval'.*->"):
        bench.with_track(alone, train)  # the finetuning track would lose its slot


def test_planning_changes_take_only_the_flags_given():
    import argparse

    m = load_bench("tdmpc2_racing")
    unset = {"uncertainty": None, "uncertainty_coef": None, "max_std": None, "prior_mean": None}
    assert m.planning_changes(argparse.Namespace(**unset, plan_without_termination=False)) == {}
    changes = m.planning_changes(
        argparse.Namespace(**unset | {"max_std": 0.5}, plan_without_termination=True)
    )
    assert changes == {"max_std": 0.5, "episodic": False}
    TDMPC2Config().replace(**changes)  # each a config field
