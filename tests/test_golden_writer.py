"""pia.golden writes an agent's golden folder that reads back exactly (state, inputs under
`in/`, outputs, sidecar with provenance and tolerances), and its command line refuses to
overwrite goldens without --regen."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from pia import checkpoint, golden
from pia.iql.config import preset


def _golden() -> golden.AgentGolden:
    rng = np.random.default_rng(0)
    state = {"w": rng.normal(size=(3, 2)).astype(np.float32), "b": np.zeros(2, np.float32)}
    return golden.AgentGolden(
        state=state,
        config=preset("tiny"),
        inputs={"obs": rng.normal(size=(4, 3)).astype(np.float32)},
        outputs={"y": rng.normal(size=(4, 2)).astype(np.float32)},
        tolerances={"y": {"atol": 1e-6, "unit": "value", "reason": "test"}},
        seed=7,
        obs_dim=3,
        act_dim=2,
        note="a note",
    )


def test_written_golden_reads_back_exactly(tmp_path):
    g = _golden()
    out = tmp_path / "agent"
    golden.write_agent_golden(out, "reference/golden_test.py", g)
    with np.load(out / "outputs.npz", allow_pickle=False) as data:
        assert sorted(data.files) == ["in/obs", "y"]
        np.testing.assert_array_equal(data["in/obs"], g.inputs["obs"])
        np.testing.assert_array_equal(data["y"], g.outputs["y"])
    state = checkpoint.load(out / "params", g.state)
    for k in g.state:
        np.testing.assert_array_equal(np.asarray(state[k]), g.state[k])
    meta = json.loads((out / "outputs.json").read_text())
    assert meta["generator"] == "reference/golden_test.py" and meta["seed"] == 7
    assert meta["inputs"] == ["obs"] and meta["tolerances"] == g.tolerances
    assert meta["note"] == "a note"
    assert meta["config"] == json.loads(json.dumps(g.config.to_dict()))
    assert (meta["obs_dim"], meta["act_dim"]) == (3, 2) and "numpy" in meta["versions"]


def test_regen_main_refuses_to_overwrite_without_the_flag(tmp_path, monkeypatch):
    out = tmp_path / "agent"
    monkeypatch.setattr(sys, "argv", ["golden_test.py"])
    golden.regen_main(out, "reference/golden_test.py", "doc", _golden)  # first write: fine
    before = (out / "outputs.npz").read_bytes()
    with pytest.raises(SystemExit, match="pass --regen"):
        golden.regen_main(out, "reference/golden_test.py", "doc", _golden)
    assert (out / "outputs.npz").read_bytes() == before
    monkeypatch.setattr(sys, "argv", ["golden_test.py", "--regen"])
    golden.regen_main(out, "reference/golden_test.py", "doc", _golden)
