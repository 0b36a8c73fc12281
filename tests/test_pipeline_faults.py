"""Issue 13: a resumed stage refuses data or configuration that changed under it, and damaged
or odd files in a run directory are reported with their path, before any work."""

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

import cli
from pia.env.observation import LAYOUT_NAME
from pia.pipeline import finetune as finetune_mod
from pia.pipeline.rundir import RunDir
from pia.store import DatasetMeta, DatasetWriter

META = dict(obs_layout=LAYOUT_NAME, obs_dim=125, act_dim=3, action_semantics="acgym-delta-v1",
            track_id="my_ac_track", source_id="target", dynamics="assetto_corsa")  # fmt: skip


def add_episodes(path: Path, episodes: int, seed: int = 0, length: int = 12) -> Path:
    """Write (or append) random episodes to a dataset in the pipeline's format."""
    rng = np.random.default_rng(seed)
    with DatasetWriter(path, DatasetMeta(**META), durable=False) as w:
        for _ in range(episodes):
            obs = rng.standard_normal((length + 1, 125))
            act, rew = rng.uniform(-1, 1, (length, 3)), rng.standard_normal(length)
            w.add_episode(obs, act, rew, terminated=False, truncated=True)
    return path


def args(run_dir: Path, data: Path, *extra: str) -> list[str]:
    """Smoke preset with B_offline = the external dataset `data` only (nothing generated)."""
    return ["--preset", "smoke", "--run-dir", str(run_dir), "--buffer.sim_tracks",
            "--buffer.ode_tracks", "--buffer.datasets", str(data), *extra]  # fmt: skip


@pytest.fixture
def built(tmp_path):
    data = add_episodes(tmp_path / "ac", 4)
    run_dir = tmp_path / "run"
    assert cli.main(["build-buffer", *args(run_dir, data)]) == 0
    return run_dir, data


def _never(*a, **k):
    raise AssertionError("work started before the error")


# --- item 5: what each stage consumed is recorded and checked on resume ------------------


def test_episodes_appended_to_an_external_dataset_are_refused(built, capsys):
    run_dir, data = built
    entry = json.loads((run_dir / "buffer.json").read_text())["datasets"][0]
    assert entry["episodes"] == 4 and entry["fingerprint"].startswith("sha256:")
    add_episodes(data, 2, seed=1)
    capsys.readouterr()
    for command in ("pretrain", "build-buffer", "run"):
        assert cli.main([command, *args(run_dir, data)]) == 2
        err = capsys.readouterr().err
        assert f"{data} held 4 committed episodes when recorded and holds 6 now" in err, err
        assert "appended" in err
    assert not (run_dir / "checkpoints").exists()
    assert json.loads((run_dir / "buffer.json").read_text())["datasets"][0] == entry


def test_rewritten_content_with_the_same_counts_is_refused(built, capsys):
    run_dir, data = built
    with open(data / "reward.npy", "r+b") as f:  # rows after the 128-byte header
        f.seek(128 + 8)
        f.write(np.float32(123.0).tobytes())
    assert cli.main(["pretrain", *args(run_dir, data)]) == 2
    err = capsys.readouterr().err
    assert f"{data}: same counts, but its content fingerprint changed" in err, err


def test_a_run_without_config_json_but_with_stage_outputs_is_refused(built, capsys):
    run_dir, data = built
    (run_dir / "config.json").unlink()
    assert cli.main(["pretrain", *args(run_dir, data, "--pretrain.steps", "7")]) == 2
    err = capsys.readouterr().err
    assert "holds stage outputs (buffer.json, metrics.jsonl" in err and "no config.json" in err
    assert not (run_dir / "config.json").exists()


def test_a_replaced_config_json_is_caught_by_what_the_stages_recorded(built, capsys):
    run_dir, data = built
    blob = json.loads((run_dir / "config.json").read_text())
    blob["pretrain"]["steps"] = 41
    (run_dir / "config.json").write_text(json.dumps(blob))
    assert cli.main(["pretrain", *args(run_dir, data, "--pretrain.steps", "41")]) == 2
    err = capsys.readouterr().err
    assert f"{run_dir / 'buffer.json'} was written under another configuration" in err, err


def test_a_checkpoint_of_another_buffer_or_vocabulary_is_refused(built):
    from pia.pipeline.pretrain import check_provenance, provenance

    run_dir, _ = built
    run = RunDir(run_dir)
    cfg = run.load_config()
    record = provenance(run, cfg)
    check_provenance("ck", dict(record), run, cfg, tuple(record))  # its own inputs: accepted
    with pytest.raises(ValueError, match="ck was made with another B_offline"):
        check_provenance("ck", {**record, "buffer_sha256": "sha256:0"}, run, cfg, tuple(record))
    with pytest.raises(ValueError, match="ck was made with another track vocabulary"):
        check_provenance("ck", {**record, "track_vocab": ["a", "b"]}, run, cfg, tuple(record))
    with pytest.raises(ValueError, match="ck has 5 track slots; .* 2 tracks"):
        check_provenance("ck", {"config": {"num_tracks": 5}}, run, cfg, ("track_vocab",))


def test_b_online_changed_outside_the_run_is_refused(tmp_path):
    from pia.pipeline.finetune import _check_online

    online = add_episodes(tmp_path / "online", 3)
    _check_online(online, 3, Path("ck"))  # all updated
    _check_online(online, 2, Path("ck"))  # a crash cut the updates of the last one
    with pytest.raises(ValueError, match="holds 3 committed episodes, but checkpoint ck .* 1"):
        _check_online(online, 1, Path("ck"))


def test_fingerprint_windows_and_record(tmp_path):
    from pia.pipeline.fingerprint import EDGE_BYTES, SAMPLES, WHOLE_BYTES, dataset_record, windows

    assert windows(100) == [(0, 100)]
    big = 50 * WHOLE_BYTES
    spans = windows(big)
    assert len(spans) == SAMPLES + 2 and spans[0] == (0, EDGE_BYTES)
    assert spans[-1] == (big - EDGE_BYTES, EDGE_BYTES)
    assert all(0 <= s and s + n <= big for s, n in spans)
    data = add_episodes(tmp_path / "d", 2)
    first = dataset_record(data)
    assert dataset_record(data) == first  # deterministic
    add_episodes(data, 1, seed=5)
    assert dataset_record(data)["episodes"] == 3
    assert dataset_record(data)["fingerprint"] != first["fingerprint"]


# --- item 8: damaged files and unwritable folders ---------------------------------------


@pytest.fixture(scope="module")
def healthy(tmp_path_factory):
    """A run directory (external buffer) with a real pretrained checkpoint of the tiny agent."""
    import jax

    from pia.env.actions import ACT_DIM
    from pia.env.observation import OBS_DIM
    from pia.pipeline.pretrain import agent_config, provenance
    from pia.tdmpc2 import agent

    root = tmp_path_factory.mktemp("healthy")
    data = add_episodes(root / "ac", 4)
    run_dir = root / "run"
    assert cli.main(["build-buffer", *args(run_dir, data)]) == 0
    run = RunDir(run_dir)
    cfg = run.load_config()
    tcfg = agent_config(cfg)
    state = agent.init(jax.random.PRNGKey(0), tcfg, OBS_DIM, ACT_DIM)
    agent.save(run.checkpoints / "pretrained", state, tcfg, provenance(run, cfg))
    return run_dir, data


@pytest.fixture
def copy_of(healthy, tmp_path, monkeypatch):
    run_dir, data = healthy
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    monkeypatch.setattr(finetune_mod, "run_episode", _never)
    return copy, data


def _damage_npz(path):
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))


DAMAGES = {
    "npz-empty": ("pretrained.npz", lambda p: p.write_bytes(b""), "arrays are unreadable"),
    "npz-truncated": ("pretrained.npz", lambda p: p.write_bytes(p.read_bytes()[:1000]),
                      "arrays are unreadable"),
    "npz-bit-flip": ("pretrained.npz", _damage_npz, "arrays are unreadable"),
    "json-garbage": ("pretrained.json", lambda p: p.write_text("{\"format"),
                     "not valid JSON"),
    "json-no-config": ("pretrained.json",
                       lambda p: p.write_text(json.dumps({"format": "pia-tdmpc2-v1"})),
                       "KeyError: 'config'"),
}  # fmt: skip


@pytest.mark.parametrize("name", DAMAGES)
@pytest.mark.parametrize("command", ["eval", "finetune"])
def test_damaged_checkpoint_names_the_file(copy_of, capsys, command, name):
    run_dir, data = copy_of
    file, damage, message = DAMAGES[name]
    if name == "json-no-config":  # keep whatever format the agent writes
        fmt = json.loads((run_dir / "checkpoints" / file).read_text())["format"]
        damage = lambda p: p.write_text(json.dumps({"format": fmt}))  # noqa: E731
    damage(run_dir / "checkpoints" / file)
    assert cli.main([command, *args(run_dir, data)]) == 2
    err = capsys.readouterr().err
    assert "checkpoints/pretrained" in err and message in err, err


def test_healthy_copy_evaluates(copy_of, monkeypatch):
    """The damage cases above fail because of the damage: the same copy, undamaged, loads."""
    from pia.pipeline.evaluate import latest_checkpoint
    from pia.pipeline.pretrain import load_agent

    run_dir, _ = copy_of
    run = RunDir(run_dir)
    state, tcfg, meta = load_agent(latest_checkpoint(run), run, run.load_config())
    assert meta["track_vocab"] == ["my_ac_track", "redwood"] and tcfg.num_tracks == 2


def test_read_only_run_directory_is_refused_before_the_evaluation(copy_of, capsys, monkeypatch):
    run_dir, data = copy_of
    real = tempfile.mkstemp

    def read_only(*a, dir=None, **k):  # root ignores permission bits: refuse as EACCES would
        if dir is not None and Path(dir).resolve().is_relative_to(run_dir.resolve()):
            raise PermissionError(13, "Permission denied", str(dir))
        return real(*a, dir=dir, **k)

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    assert cli.main(["eval", *args(run_dir, data)]) == 2  # run_episode would raise: not reached
    err = capsys.readouterr().err
    assert f"{run_dir} is not writable (Permission denied)" in err, err
    assert not (run_dir / "eval.json").exists()


def test_the_writability_probe_meets_a_real_unwritable_folder():
    folder = Path("/sys/kernel")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder)
    except OSError:
        pass
    else:  # pragma: no cover - a system where /sys takes files
        Path(tmp).unlink()
        pytest.skip("/sys/kernel is writable here")
    with pytest.raises(ValueError, match="/sys/kernel is not writable"):
        RunDir(folder).check_writable()


@pytest.mark.parametrize("text", ["", '{"seed": ', "[1]", "\x00\xff"])
@pytest.mark.parametrize("command", ["pretrain", "report"])
def test_damaged_run_config_names_the_file(built, capsys, command, text):
    run_dir, data = built
    (run_dir / "config.json").write_text(text, errors="surrogateescape")
    extra = args(run_dir, data) if command == "pretrain" else ["--run-dir", str(run_dir)]
    assert cli.main([command, *extra]) == 2
    assert f"{run_dir / 'config.json'}: " in capsys.readouterr().err


def test_hand_edited_bad_value_in_config_json_names_file_and_field(built, capsys):
    run_dir, _ = built
    blob = json.loads((run_dir / "config.json").read_text())
    blob["pretrain"]["steps"] = -5
    (run_dir / "config.json").write_text(json.dumps(blob))
    assert cli.main(["report", "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert f"{run_dir / 'config.json'}: --pretrain.steps -5: must be an integer >= 1" in err


@pytest.mark.parametrize("text", ['{"datasets": ', '{"datasets": 3}', "[]"])
def test_damaged_buffer_json_names_the_file(built, capsys, text):
    run_dir, data = built
    (run_dir / "buffer.json").write_text(text)
    assert cli.main(["pretrain", *args(run_dir, data)]) == 2
    assert f"{run_dir / 'buffer.json'}: " in capsys.readouterr().err


def test_damaged_episode_summary_names_the_file(built, capsys, monkeypatch):
    from pia.pipeline import baselines

    run_dir, _ = built
    (run_dir / "episodes").mkdir()
    (run_dir / "episodes" / "finetune-0000.json").write_text('{"episode": 0, ')
    monkeypatch.setattr(baselines, "baseline_summaries", _never)
    assert cli.main(["report", "--run-dir", str(run_dir)]) == 2
    assert "finetune-0000.json: not valid JSON" in capsys.readouterr().err


# --- missing prerequisites: refused before config.json is written ------------------------


@pytest.mark.parametrize(
    "command, message",
    [
        ("pretrain", "buffer.json not found: run `cli.py build-buffer"),
        ("finetune", "buffer.json not found"),
        ("eval", "no checkpoint in"),
        ("report", "config.json not found"),
    ],
)
def test_a_stage_without_its_inputs_writes_nothing(tmp_path, capsys, command, message):
    run_dir = tmp_path / "new"
    assert cli.main([command, "--preset", "smoke", "--run-dir", str(run_dir)]) == 2
    assert message in capsys.readouterr().err
    assert not run_dir.exists()  # a corrected rerun with other flags is not refused


def test_finetune_without_pretrained_and_eval_of_a_missing_checkpoint(built, capsys):
    run_dir, data = built
    assert cli.main(["finetune", *args(run_dir, data)]) == 2
    assert "pretrained.json not found: run `cli.py pretrain" in capsys.readouterr().err
    missing = run_dir / "nothing"
    assert cli.main(["eval", *args(run_dir, data, "--checkpoint", str(missing))]) == 2
    assert f"{missing}.json not found: --checkpoint" in capsys.readouterr().err
