"""Golden outputs of the learning agents (golden/<agent>/, `cli.py golden <agent> --regen`):
pia.tdmpc2 (world-model parameters), pia.fowm and pia.iql (whole states, with the plan noise
stored as arrays). The stored parameters and inputs are fed through the current code and
every output is compared with its stored value under the sidecar's tolerances."""

import importlib

import numpy as np
import pytest

from pia import golden
from pia.golden import agents

AGENTS = ("tdmpc2", "fowm", "iql")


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
    moved[key].flat[3] += 1e-6
    report = golden.compare_file(meta, stored, moved)
    assert report.startswith(f"golden/iql/params.npz: {key}: 1 of {stored[key].size} values")
    assert "(|diff| <= 1e-07 + 0 |golden| weight)" in report, report
    index = tuple(int(i) for i in np.unravel_index(3, stored[key].shape))
    assert f"first at index {index}" in report, report
