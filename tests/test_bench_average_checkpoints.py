"""bench/average_checkpoints.py: the mean of kept snapshots' weights as one checkpoint."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from bench_scripts import load_bench

from pia import checkpoint
from pia.tdmpc2 import agent
from pia.tdmpc2.config import preset

CFG = preset("tiny", num_tracks=2)


def _keep(run, step: int, seed: int, cfg=CFG):
    state = agent.init(jax.random.PRNGKey(seed), cfg, 9, 3)
    state = state._replace(step=np.int32(step))
    path = run / "checkpoints" / f"pretrain-step-{step:06d}"
    agent.save(path, state, cfg, {"stage": "pretrain-snapshot", "track_vocab": ["a", "b"]})
    return state


def test_average_is_the_mean_of_weights_and_the_rest_is_the_last(tmp_path):
    avg = load_bench("average_checkpoints")
    first, last = _keep(tmp_path, 100, 0), _keep(tmp_path, 200, 1)
    avg.main([str(tmp_path), "--steps", "200", "100", "--name", "mean2"])
    state, cfg = agent.load(tmp_path / "checkpoints" / "mean2")
    assert cfg == CFG
    for got, a, b in zip(*(jax.tree.leaves(s.params) for s in (state, first, last)), strict=True):
        np.testing.assert_allclose(got, (np.asarray(a) + np.asarray(b)) / 2, rtol=1e-6)
    for got, a, b in zip(*(jax.tree.leaves(s.target_q) for s in (state, first, last)), strict=True):
        np.testing.assert_allclose(got, (np.asarray(a) + np.asarray(b)) / 2, rtol=1e-6)
    pairs = zip(jax.tree.leaves(state.params), jax.tree.leaves(last.params), strict=True)
    assert any(not np.allclose(got, b) for got, b in pairs)  # not a copy of the last
    np.testing.assert_array_equal(state.key, last.key)
    assert int(state.step) == 200
    meta = checkpoint.load_meta(tmp_path / "checkpoints" / "mean2")
    assert meta["stage"] == "pretrain-average"
    assert meta["averaged"] == ["pretrain-step-000100", "pretrain-step-000200"]
    assert meta["track_vocab"] == ["a", "b"]


def test_refuses_other_configs_missing_snapshots_and_pipeline_names(tmp_path):
    avg = load_bench("average_checkpoints")
    _keep(tmp_path, 100, 0)
    _keep(tmp_path, 200, 1, cfg=CFG.replace(discount=0.9))
    with pytest.raises(SystemExit, match="other agent configurations"):
        avg.main([str(tmp_path), "--steps", "100", "200"])
    with pytest.raises(SystemExit, match="pretrain-step-000300.json: no such checkpoint"):
        avg.main([str(tmp_path), "--steps", "100", "300"])
    with pytest.raises(SystemExit, match="at least 2"):
        avg.main([str(tmp_path), "--steps", "100"])
    with pytest.raises(SystemExit, match="--name 'pretrained'"):
        avg.main([str(tmp_path), "--steps", "100", "200", "--name", "pretrained"])
    assert not list((tmp_path / "checkpoints").glob("pretrain-average*"))
