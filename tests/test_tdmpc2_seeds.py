"""Seeds in one process (issue 18): the vmapped update equals S single-seed updates, and
`cli.py pretrain-seeds` gives each run directory what `cli.py pretrain` gives it alone.

Compilations are the cost: every test uses the smoke preset's agent config (batch 32, the
racing env's 125 observations and 3 actions) and S = 3, so `update` and `update_many` compile
once per session.

Tolerance (float32, parameter and metric units): atol 1e-5 + rtol 1e-5. vmap batches the
matmuls, which then sum in another order; the largest difference measured was 1.5e-7 over 40
updates of the tiny test config and 1.0e-6 over the 40 smoke pretraining updates, a tenth of
atol. RNG keys, step counters and the sampler's RNG state are compared exactly.
"""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

import cli
from pia.pipeline.rundir import RunDir
from pia.tdmpc2 import agent, seeds

ATOL, RTOL = 1e-5, 1e-5
S = 3
OBS_DIM, ACT_DIM = 125, 3
# a short pretraining (compilation dominates): checkpoints at 2 and 4, metric lines at 0, 2, 4
BUDGET = ["--pretrain.steps", "4", "--pretrain.checkpoint_every", "2", "--pretrain.log_every", "2"]


def _smoke():
    from pia.commands.pipeline import builtin_presets

    return builtin_presets()["smoke"]


def _tcfg():
    from pia.pipeline.methods import agent_adapter

    return agent_adapter(_smoke()).config


def _batch(rng, cfg) -> dict:
    B, H = cfg.batch_size, cfg.horizon
    terminated = np.zeros((B, H), np.float32)
    terminated[:, -1] = rng.uniform(size=B) < 0.2  # episode ends only at a window's end
    return {
        "obs": rng.normal(size=(B, H + 1, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (B, H, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=(B, H)).astype(np.float32),
        "terminated": terminated,
        "track_id": rng.integers(0, cfg.num_tracks, B).astype(np.int32),
        "source_id": rng.integers(0, cfg.num_sources, B).astype(np.int32),
    }


def _assert_close(single, many, where: str) -> None:
    """Float leaves within (ATOL, RTOL); integer leaves (keys, steps) exactly equal."""
    a, treedef = jax.tree_util.tree_flatten_with_path(single)
    b = jax.tree_util.tree_leaves(many)
    assert len(a) == len(b), where
    for (path, x), y in zip(a, b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        name = f"{where}{jax.tree_util.keystr(path)}"
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(y, x, rtol=RTOL, atol=ATOL, err_msg=name)
        else:
            np.testing.assert_array_equal(y, x, err_msg=name)


def test_update_many_equals_single_seed_updates():
    cfg = _tcfg()
    keys = np.stack([jax.random.PRNGKey(s) for s in range(S)])
    singles = [agent.init(jax.random.PRNGKey(s), cfg, OBS_DIM, ACT_DIM) for s in range(S)]
    many = seeds.init_many(keys, cfg, OBS_DIM, ACT_DIM)
    for i in range(S):  # init_many is exactly the stack of the single-seed inits
        leaves = jax.tree_util.tree_leaves(singles[i]), jax.tree_util.tree_leaves(many)
        for x, y in zip(*leaves, strict=True):
            np.testing.assert_array_equal(np.asarray(y)[i], np.asarray(x))
    rngs = [np.random.default_rng(10 + s) for s in range(S)]
    before = seeds.TRACES["update_many"]
    for step in range(3):
        batches = [_batch(r, cfg) for r in rngs]
        many, info = seeds.update_many(many, cfg, batches)
        for i in range(S):
            singles[i], one = agent.update(singles[i], cfg, batches[i])
            _assert_close(singles[i], seeds.unstack(many, i), f"update {step} seed {i}")
            _assert_close(one, {k: v[i] for k, v in info.items()}, f"info {step} seed {i}")
    assert seeds.TRACES["update_many"] - before <= 1, "update_many recompiled"
    assert seeds.num_seeds(many) == S and np.asarray(many.step).tolist() == [3] * S


def test_update_many_refuses_bad_inputs():
    cfg = _tcfg()
    many = seeds.init_many(np.stack([jax.random.PRNGKey(s) for s in range(S)]), cfg, 125, 3)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="2 batches for 3 seeds"):
        seeds.update_many(many, cfg, [_batch(rng, cfg)] * 2)
    bad = _batch(rng, cfg)
    bad["obs"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="seed index 2"):
        seeds.update_many(many, cfg, [_batch(rng, cfg), _batch(rng, cfg), bad])
    small = {k: v[:8] for k, v in _batch(rng, cfg).items()}
    with pytest.raises(ValueError, match="same size"):
        seeds.update_many(many, cfg, [_batch(rng, cfg), small, _batch(rng, cfg)])
    with pytest.raises(ValueError, match="not a seed-stacked state"):
        seeds.num_seeds(seeds.unstack(many, 0))
    with pytest.raises(ValueError, match=r"\(S, 2\)"):
        seeds.init_many(jax.random.PRNGKey(0), cfg, 125, 3)
    with pytest.raises(IndexError):
        seeds.unstack(many, 3)


# --- pretraining S run directories ------------------------------------------------------------


@pytest.fixture(scope="module")
def buffers(tmp_path_factory):
    """Smoke run directories of seeds 0..S-1 with their buffers built (BUDGET flags)."""
    root = tmp_path_factory.mktemp("seeds")
    for s in range(S):
        args = ["--preset", "smoke", "--seed", str(s), "--run-dir", str(root / f"b{s}")]
        assert cli.main(["build-buffer", *args, *BUDGET]) == 0
    return root


def _copies(buffers, tmp_path, name: str, n: int = S) -> str:
    for s in range(n):
        shutil.copytree(buffers / f"b{s}", tmp_path / f"{name}{s}")
    return str(tmp_path / f"{name}{{seed}}")


def _pretrain_lines(run_dir) -> list[dict]:
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [r for r in rows if r.get("stage") == "pretrain"]


def test_pretrain_seeds_equals_single_seed_pretraining_and_resumes(
    buffers, tmp_path, interrupt, capsys
):
    from pia.checkpoint import load_meta

    single = _copies(buffers, tmp_path, "single")
    many = _copies(buffers, tmp_path, "many")
    for s in range(S):
        args = ["--preset", "smoke", "--seed", str(s), "--run-dir", single.format(seed=s)]
        assert cli.main(["pretrain", *args, *BUDGET]) == 0
    seeds_args = ["pretrain-seeds", "--preset", "smoke", "--seeds", *map(str, range(S)),
                  "--run-dir", many, *BUDGET]  # fmt: skip
    # interrupted after the checkpoint at step 2 (every seed's), then resumed
    restore = interrupt(seeds, "update_many", 3)
    with pytest.raises(KeyboardInterrupt):
        cli.main(seeds_args)
    restore()
    capsys.readouterr()
    assert cli.main(seeds_args) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["seed"] for r in out["runs"]] == list(range(S))
    for s in range(S):
        a, b = tmp_path / f"single{s}", tmp_path / f"many{s}"
        for name in ("pretrained", "pretrain-latest"):
            sa, _ = agent.load(a / "checkpoints" / name)
            sb, _ = agent.load(b / "checkpoints" / name)
            _assert_close(sa, sb, f"seed {s} {name}")
            ma, mb = load_meta(a / "checkpoints" / name), load_meta(b / "checkpoints" / name)
            assert {**ma, "versions": None} == {**mb, "versions": None}, (s, name)  # RNG too
        la, lb = _pretrain_lines(a), _pretrain_lines(b)
        assert [r["step"] for r in lb] == [r["step"] for r in la] == [0, 2, 4], s
        for ra, rb in zip(la, lb, strict=True):
            assert set(ra) == set(rb), (s, ra["step"])
            for k in ra:
                if k.startswith(("train/", "probe/")):
                    np.testing.assert_allclose(rb[k], ra[k], rtol=RTOL, atol=ATOL, err_msg=k)
        assert (a / "agent.json").read_text() == (b / "agent.json").read_text()
        # `cli.py pretrain` (so `cli.py run`) on the run directory finds stage B done
        args = ["--preset", "smoke", "--seed", str(s), "--run-dir", str(b)]
        assert cli.main(["pretrain", *args, *BUDGET]) == 0
        assert json.loads(capsys.readouterr().out)["resumed"] == "done"
    assert cli.main(seeds_args) == 0  # all done: nothing redone
    assert all(r["resumed"] == "done" for r in json.loads(capsys.readouterr().out)["runs"])
    assert [r["step"] for r in _pretrain_lines(tmp_path / "many0")] == [0, 2, 4]


def test_pretrain_seeds_refuses_before_any_work(buffers, tmp_path, capsys):
    many = _copies(buffers, tmp_path, "m", n=2)
    base = ["pretrain-seeds", "--preset", "smoke", *BUDGET]

    def refused(args, text):
        assert cli.main(base + args) == 2
        err = capsys.readouterr().err
        assert text in err, err

    refused(["--seeds", "--run-dir", many], "--seeds: give at least one seed")
    refused(["--seeds", "0", "0", "--run-dir", many], "a seed is given twice")
    refused(["--seeds", "0", "1", "--run-dir", str(tmp_path / "m0")], "has no '{seed}'")
    refused(["--seeds", "0", "1", "--run-dir", str(tmp_path / "m{seed}{x}")], "no other braces")
    refused(["--seeds", "0", "1", "--seed", "3", "--run-dir", many], "--seeds alone")
    refused(["--seeds", "0", "1", "--run-dir", many, "--method", "fowm"], "TD-MPC2 methods")
    # a run directory made under other options (here, a longer pretraining)
    refused(["--seeds", "0", "1", "--run-dir", many, "--pretrain.steps", "6"],
            f"{tmp_path / 'm0'} holds a run with another configuration")  # fmt: skip
    refused(["--seeds", "0", "1", "2", "--run-dir", many], "build-buffer")  # m2 has no buffer
    assert not (tmp_path / "m0" / "checkpoints").exists()


def test_pretrain_many_refuses_other_fields_and_mismatched_resume_steps(
    buffers, tmp_path, interrupt
):
    from pia.pipeline.flags import apply
    from pia.pipeline.pretrain_many import check_seeds, pretrain_many

    cfgs = [apply(_smoke(), {"seed": s, "pretrain.steps": 4, "pretrain.checkpoint_every": 2,
                             "pretrain.log_every": 2}) for s in range(2)]  # fmt: skip
    runs = [RunDir(tmp_path / f"r{s}") for s in range(2)]
    other = dataclasses.replace(cfgs[1], agent=dataclasses.replace(cfgs[1].agent, discount=0.9))
    with pytest.raises(ValueError, match=r"differs .* in agent.discount \(agent.discount: 0.9 vs"):
        check_seeds(runs, [cfgs[0], other])
    with pytest.raises(ValueError, match="each seed once"):
        check_seeds(runs, [cfgs[0], cfgs[0]])
    with pytest.raises(ValueError, match="--method iql: seeds in one process"):
        check_seeds(runs, [dataclasses.replace(c, method="iql") for c in cfgs])
    # seed 0 interrupted after its checkpoint at step 2, seed 1 not started
    template = _copies(buffers, tmp_path, "c", n=2)
    restore = interrupt(agent, "update", 3)
    with pytest.raises(KeyboardInterrupt):
        cli.main(["pretrain", "--preset", "smoke", "--seed", "0", "--run-dir",
                  template.format(seed=0), *BUDGET])  # fmt: skip
    restore()
    runs = [RunDir(tmp_path / f"c{s}") for s in range(2)]
    with pytest.raises(ValueError, match=r"c0 at step 2, .*c1 at step 0"):
        pretrain_many(runs, cfgs)
    assert not (tmp_path / "c1" / "agent.json").exists()  # refused before writing anything
