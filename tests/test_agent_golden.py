"""Golden outputs of the learning agents (golden/<agent>/, written by reference/golden_<agent>.py
--regen): pia.tdmpc2 (world-model parameters), pia.fowm and pia.iql (whole states, with the
plan noise stored as arrays). The stored parameters and inputs are fed through the current
code and every output is compared with its stored value under the per-quantity tolerance of
the JSON sidecar."""

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from pia import checkpoint
from pia.fowm.config import FOWMConfig
from pia.iql.config import IQLConfig
from pia.tdmpc2.config import TDMPC2Config

ROOT = Path(__file__).resolve().parents[1]

AGENTS = {
    # name: (config class, the generator's function building the stored parameters or state)
    "tdmpc2": (TDMPC2Config, "golden_params"),
    "fowm": (FOWMConfig, "golden_state"),
    "iql": (IQLConfig, "golden_state"),
}


def _generator(name: str):
    path = ROOT / "reference" / f"golden_{name}.py"
    spec = importlib.util.spec_from_file_location(f"golden_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compare(name: str, got: np.ndarray, want: np.ndarray, atol: float, unit: str) -> None:
    assert got.shape == want.shape, f"{name}: shape {got.shape}, golden {want.shape}"
    diff = np.abs(got.astype(np.float64) - want.astype(np.float64))
    bad = np.argwhere(diff > atol)
    if len(bad):
        worst = tuple(int(i) for i in np.unravel_index(diff.argmax(), diff.shape))
        raise AssertionError(
            f"{name}: {len(bad)} of {diff.size} values differ by more than {atol} {unit}; "
            f"max diff {diff.max():.3g} at {worst}, first bad index {tuple(int(i) for i in bad[0])}"
        )


@pytest.fixture(scope="module", params=sorted(AGENTS))
def golden(request):
    """(agent name, sidecar, arrays, generator module, golden config) of one agent."""
    name = request.param
    folder = ROOT / "golden" / name
    meta = json.loads((folder / "outputs.json").read_text())
    with np.load(folder / "outputs.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    gen = _generator(name)
    cfg = AGENTS[name][0].from_dict(meta["config"])
    assert cfg == gen.golden_config(), f"golden {name} config changed: regenerate with --regen"
    return name, meta, arrays, gen, cfg


def test_init_reproduces_the_stored_parameters(golden):
    name, _, _, gen, cfg = golden
    fresh = getattr(gen, AGENTS[name][1])(cfg)
    stored = checkpoint.load(ROOT / "golden" / name / "params", fresh)
    for (path, a), b in zip(
        jax.tree_util.tree_flatten_with_path(fresh)[0],
        jax.tree_util.tree_leaves(stored),
        strict=True,
    ):
        _compare(jax.tree_util.keystr(path), np.asarray(a), np.asarray(b), 1e-7, "weight")


def test_outputs_match_golden(golden):
    name, meta, arrays, gen, cfg = golden
    template = getattr(gen, AGENTS[name][1])(cfg)  # structure only: load replaces every leaf
    stored = checkpoint.load(ROOT / "golden" / name / "params", template)
    inputs = {k[3:]: v for k, v in arrays.items() if k.startswith("in/")}
    outputs = gen.compute_outputs(stored, cfg, inputs)
    assert set(outputs) == set(meta["tolerances"])
    for key, tol in meta["tolerances"].items():
        _compare(key, outputs[key], arrays[key], tol["atol"], tol["unit"])


@pytest.mark.parametrize(
    "name, index, value, unit",
    [("z", (1, 2), 0.5, "simplex weight"), ("q", (0, 1), 0.25, "value")],
)
def test_comparison_reports_where_and_by_how_much(name, index, value, unit):
    want = np.zeros((2, 3), np.float32)
    got = want.copy()
    got[index] = value
    where = rf"\({index[0]}, {index[1]}\)"
    with pytest.raises(AssertionError, match=rf"{name}: 1 of 6 .* max diff {value:g} at {where}"):
        _compare(name, got, want, 1e-6, unit)
