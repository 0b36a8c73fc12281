"""Golden outputs of pia.tdmpc2 (golden/tdmpc2/, written by reference/golden_tdmpc2.py --regen).

The stored parameters and inputs are fed through the current code and every output is compared
with its stored value under the per-quantity tolerance of the JSON sidecar.
"""

import importlib.util
import json
from pathlib import Path

import jax
import numpy as np
import pytest

from pia import checkpoint
from pia.tdmpc2 import world_model as wm
from pia.tdmpc2.config import TDMPC2Config

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "golden" / "tdmpc2"


def _generator():
    spec = importlib.util.spec_from_file_location(
        "golden_tdmpc2", ROOT / "reference/golden_tdmpc2.py"
    )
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


def test_init_reproduces_the_stored_parameters(golden):
    meta, _ = golden
    gen = _generator()
    cfg = TDMPC2Config.from_dict(meta["config"])
    assert cfg == gen.golden_config(), "golden config changed: regenerate with --regen"
    fresh = gen.golden_params(cfg)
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
    cfg = TDMPC2Config.from_dict(meta["config"])
    template = wm.init(jax.random.PRNGKey(0), cfg, meta["obs_dim"], meta["act_dim"])
    params = checkpoint.load(GOLDEN / "params", template)
    inputs = {k[3:]: v for k, v in arrays.items() if k.startswith("in/")}
    outputs = gen.compute_outputs(params, cfg, inputs)
    assert set(outputs) == set(meta["tolerances"])
    for name, tol in meta["tolerances"].items():
        _compare(name, outputs[name], arrays[name], tol["atol"], tol["unit"])


def test_comparison_reports_where_and_by_how_much():
    want = np.zeros((2, 3), np.float32)
    got = want.copy()
    got[1, 2] = 0.5
    with pytest.raises(AssertionError, match=r"z: 1 of 6 .* max diff 0.5 at \(1, 2\)"):
        _compare("z", got, want, 1e-6, "simplex weight")
