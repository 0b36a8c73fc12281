"""Golden outputs of the learning agents (golden/<agent>/, `cli.py golden <agent> --regen`):
pia.tdmpc2 (world-model parameters; its update starts from agent.initial_state of them),
pia.fowm, pia.iql and pia.sac (whole states), with every random number (plan and update noise)
stored as arrays. The stored parameters and inputs are fed through the current code and
every output is compared with its stored value under the sidecar's tolerances."""

import importlib

import numpy as np
import pytest

from pia import golden
from pia.golden import agents

AGENTS = ("tdmpc2", "fowm", "iql", "sac")


@pytest.fixture(scope="module", params=AGENTS)
def agent(request):
    """(name, generator module, golden config, outputs sidecar, outputs arrays)."""
    name = request.param
    gen = importlib.import_module(f"pia.golden.{name}")
    meta, arrays = golden.load(f"{name}/outputs")
    cfg = gen.CONFIG.from_dict(meta["case"]["config"])
    assert cfg == gen.golden_config(), f"golden {name} config changed: regenerate"
    return name, gen, cfg, meta, arrays


def test_init_reproduces_the_stored_parameters(agent):
    name, gen, cfg, _, _ = agent
    meta, stored = golden.load(f"{name}/params")
    fresh = agents.checkpoint_arrays(gen.golden_state(cfg))
    report = golden.compare_file(meta, stored, fresh)
    assert report is None, report


def test_outputs_match_golden(agent):
    name, gen, cfg, meta, arrays = agent
    template = gen.golden_state(cfg)  # structure only: load replaces every leaf
    stored = agents.load_state(name, template)
    inputs = {k[3:]: arrays[k] for k in meta["inputs"]}
    outputs = gen.compute_outputs(stored, cfg, inputs)
    assert set(outputs) == set(meta["tolerances"])
    report = golden.compare_file(meta, arrays, outputs)
    assert report is None, report


def test_a_perturbed_parameter_is_named():
    meta, stored = golden.load("iql/params")
    key = "actor/mlp/0/w"
    moved = dict(stored, **{key: stored[key].copy()})
    moved[key].flat[3] += 1e-4
    report = golden.compare_file(meta, stored, moved)
    assert report.startswith(f"golden/iql/params.npz: {key}: 1 of {stored[key].size} values")
    assert "(|diff| <= 2e-05 + 0 |golden| weight)" in report, report
    index = tuple(int(i) for i in np.unravel_index(3, stored[key].shape))
    assert f"first at index {index}" in report, report


def _recomputed(name: str, change) -> tuple[dict, dict, str | None]:
    """(sidecar, golden arrays, report) of agent `name`'s outputs recomputed from its stored
    state and inputs after `change(inputs)` (compilations are the golden test's)."""
    gen = importlib.import_module(f"pia.golden.{name}")
    meta, arrays = golden.load(f"{name}/outputs")
    cfg = gen.CONFIG.from_dict(meta["case"]["config"])
    stored = agents.load_state(name, gen.golden_state(cfg))
    inputs = {k[3:]: arrays[k].copy() for k in meta["inputs"]}
    change(inputs)
    return meta, arrays, golden.compare_file(meta, arrays, gen.compute_outputs(stored, cfg, inputs))


def test_a_perturbed_update_noise_is_named():
    """Another Q pair in TD-MPC2's policy loss moves the policy loss and the policy's weights
    only; another N(0, 1) draw for one of SAC's next actions moves the Q loss and the target
    mean only."""

    def other_pi_pair(x):
        i, j = (int(v) for v in x["update_noise_pi_pair"])
        x["update_noise_pi_pair"][1] = next(k for k in range(5) if k not in (i, j))

    _, _, report = _recomputed("tdmpc2", other_pi_pair)
    lines = report.splitlines()
    assert lines[0].startswith("golden/tdmpc2/outputs.npz: update_losses: 1 of 5 values"), report
    assert "first at index (4,)" in lines[0], "the pi loss is the fifth (case.note)"
    assert [x.split(": ")[1] for x in lines] == ["update_losses", "update_stats", "update_params"]

    def next_eps(x):  # on a transition that bootstraps (discount > 0)
        x["update_noise_next_eps"][int(np.argmax(x["batch_discount"] > 0)), 1] += 0.5

    _, _, report = _recomputed("sac", next_eps)
    named = [x.split(": ")[1] for x in report.splitlines()]
    assert report.startswith("golden/sac/outputs.npz: update_losses: 1 of 3 values"), report
    assert "first at index (0,)" in report.splitlines()[0], "the Q loss is the first"
    # the policy step comes first; Adam's first step (lr g / (|g| + 1e-8), about lr sign(g))
    # keeps the Q weights within 1e-6 for a change of one target: the losses show it
    assert named == ["update_losses", "update_stats"], report
