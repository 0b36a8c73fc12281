"""Golden outputs of pia.fowm (golden/fowm/, written by reference/golden_fowm.py --regen):
the stored state, inputs and plan noise go through the current code; every output is compared
with its stored value under the sidecar's per-quantity tolerance."""

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from pia import checkpoint
from pia.fowm import agent
from pia.fowm.config import FOWMConfig

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "golden" / "fowm"


def _generator():
    spec = importlib.util.spec_from_file_location("golden_fowm", ROOT / "reference/golden_fowm.py")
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


@pytest.fixture(scope="module")
def golden():
    meta = json.loads((GOLDEN / "outputs.json").read_text())
    with np.load(GOLDEN / "outputs.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return meta, arrays


def test_init_reproduces_the_stored_state(golden):
    meta, _ = golden
    gen = _generator()
    cfg = FOWMConfig.from_dict(meta["config"])
    assert cfg == gen.golden_config(), "golden config changed: regenerate with --regen"
    fresh = gen.golden_state(cfg)
    stored = checkpoint.load(GOLDEN / "params", fresh)
    for (path, a), b in zip(
        jax.tree_util.tree_flatten_with_path(fresh)[0],
        jax.tree_util.tree_leaves(stored),
        strict=True,
    ):
        _compare(jax.tree_util.keystr(path), np.asarray(a), np.asarray(b), 1e-7, "weight")


def test_outputs_match_golden(golden):
    meta, arrays = golden
    gen = _generator()
    cfg = FOWMConfig.from_dict(meta["config"])
    template = agent.init(jax.random.PRNGKey(1), cfg, meta["obs_dim"], meta["act_dim"])
    state = checkpoint.load(GOLDEN / "params", template)
    inputs = {k[3:]: v for k, v in arrays.items() if k.startswith("in/")}
    outputs = gen.compute_outputs(state, cfg, inputs)
    assert set(outputs) == set(meta["tolerances"])
    for name, tol in meta["tolerances"].items():
        _compare(name, outputs[name], arrays[name], tol["atol"], tol["unit"])


def test_comparison_reports_where_and_by_how_much():
    want = np.zeros((2, 3), np.float32)
    got = want.copy()
    got[0, 1] = 0.25
    with pytest.raises(AssertionError, match=r"q: 1 of 6 .* max diff 0.25 at \(0, 1\)"):
        _compare("q", got, want, 1e-6, "value")
