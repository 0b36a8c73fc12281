"""`buffer.datasets`: existing pia.store datasets merged into B_offline with per-dataset
fractions (parsing, the checks that refuse unfit datasets, buffer.json, the sampler, the
track vocabulary)."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

import cli
from pia.env.observation import LAYOUT_NAME
from pia.pipeline import flags
from pia.pipeline.buffer import SOURCES, build_buffer, open_offline, track_vocab
from pia.pipeline.config import BufferConfig, FinetuneConfig, RunConfig, parse_dataset
from pia.pipeline.rundir import RunDir
from pia.store import DatasetMeta, DatasetWriter

USER_TRACK = "my_ac_track"  # not a built-in track: only a one-hot slot


def write_dataset(path, episodes=4, length=12, **changes):
    """A tiny dataset in the pipeline's format (random numbers, as recorded AC data would be)."""
    fields = dict(obs_layout=LAYOUT_NAME, obs_dim=125, act_dim=3,
                  action_semantics="acgym-delta-v1", track_id=USER_TRACK, source_id="target",
                  dynamics="assetto_corsa", policy="human")  # fmt: skip
    meta = DatasetMeta(**{**fields, **changes})
    rng = np.random.default_rng(0)
    with DatasetWriter(path, meta, durable=False) as w:
        for _ in range(episodes):
            w.add_episode(rng.standard_normal((length + 1, meta.obs_dim)),
                          rng.uniform(-1, 1, (length, meta.act_dim)), rng.standard_normal(length),
                          terminated=False, truncated=True)  # fmt: skip
    return path


def only_external(*entries: str) -> RunConfig:
    buffer = BufferConfig(datasets=entries)
    return RunConfig(buffer=buffer, finetune=FinetuneConfig(track="redwood"))


def test_entries_parse_with_the_fraction_after_the_last_colon():
    assert parse_dataset("data/ac") == ("data/ac", 1.0)
    assert parse_dataset("data/ac:0.5") == ("data/ac", 0.5)
    assert parse_dataset("/mnt/a:b/ac:0.25") == ("/mnt/a:b/ac", 0.25)
    assert parse_dataset("ac:1") == ("ac", 1.0)


@pytest.mark.parametrize(
    "entry, message",
    [
        ("ac:0", "in \\(0, 1\\]"),
        ("ac:1.5", "in \\(0, 1\\]"),
        ("ac:nan", "in \\(0, 1\\]"),
        ("ac:half", "not a fraction"),
        ("a:b/ac", "needs one"),
        ("ac:", "not a fraction"),
        (":0.5", "empty path"),
        ("", "PATH:FRACTION"),
    ],
)
def test_bad_entries_are_refused_naming_the_entry(entry, message):
    with pytest.raises(ValueError, match=message) as err:
        BufferConfig(datasets=(entry,))
    assert "buffer.datasets" in str(err.value)


def test_flag_takes_several_entries_and_the_config_round_trips():
    parser = argparse.ArgumentParser()
    flags.add_flags(parser, RunConfig)
    args = parser.parse_args(["--buffer.datasets", "A", "B:0.5"])
    cfg = flags.apply(RunConfig(), flags.overrides(args))
    assert cfg.buffer.datasets == ("A", "B:0.5")
    assert RunConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_missing_dataset_names_the_path_and_the_fix(tmp_path, capsys):
    cfg = only_external(str(tmp_path / "nothing:0.5"))
    with pytest.raises(FileNotFoundError, match="nothing.*no manifest.json.*fix the path"):
        track_vocab(cfg)
    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(tmp_path / "r"),
                     "--buffer.datasets", str(tmp_path / "nothing")])  # fmt: skip
    assert code == 2
    assert "nothing" in capsys.readouterr().err and not (tmp_path / "r" / "buffer.json").exists()


@pytest.mark.parametrize(
    "changes, found, expected",
    [
        (dict(obs_layout="other-64-v1", obs_dim=64), "other-64-v1", LAYOUT_NAME),
        (dict(act_dim=2), "act_dim 2", "act_dim 3"),
        (dict(action_semantics="absolute-v1"), "absolute-v1", "acgym-delta-v1"),
        (dict(source_id="assetto"), "assetto", "allowed: \\['ode', 'target'\\]"),
    ],
)
def test_unfit_dataset_is_refused_naming_it_what_was_found_and_expected(
    tmp_path, changes, found, expected
):
    path = write_dataset(tmp_path / "odd", **changes)
    run = RunDir(tmp_path / "run")
    with pytest.raises(ValueError, match=f"{path}.*{found}.*{expected}"):
        build_buffer(run, only_external(str(path)))
    assert not run.buffer_path.exists()


def test_empty_duplicate_and_too_small_fractions_are_refused(tmp_path):
    empty = write_dataset(tmp_path / "empty", episodes=0)
    with pytest.raises(ValueError, match="no committed episodes"):
        track_vocab(only_external(str(empty)))
    one = write_dataset(tmp_path / "one", episodes=1)
    with pytest.raises(ValueError, match="keeps none"):
        track_vocab(only_external(f"{one}:0.4"))
    with pytest.raises(ValueError, match="same dataset"):
        track_vocab(only_external(str(one), f"{tmp_path}/./one:0.5"))


def test_no_datasets_at_all_is_still_an_error(tmp_path):
    cfg = RunConfig(finetune=FinetuneConfig(track="redwood"))
    with pytest.raises(ValueError, match="no datasets configured.*buffer.datasets"):
        build_buffer(RunDir(tmp_path / "run"), cfg)


def test_buffer_of_external_datasets_only(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_dataset(tmp_path / "ac", episodes=4)
    run = RunDir(tmp_path / "run")
    cfg = only_external("ac:0.5")  # relative to the working directory
    (entry,) = build_buffer(run, cfg)
    assert entry["path"] == str(tmp_path / "ac") and entry["external"] is True
    assert (entry["track"], entry["source"], entry["fraction"]) == (USER_TRACK, "target", 0.5)
    assert json.loads(run.buffer_path.read_text())["datasets"] == [entry]
    (view,) = open_offline(run, seed=0)
    assert view.num_episodes == 2
    assert track_vocab(cfg) == sorted([USER_TRACK, "redwood"])

    # A moved dataset is reported as a buffer.datasets entry at open time.
    (tmp_path / "ac").rename(tmp_path / "moved")
    with pytest.raises(FileNotFoundError, match="buffer.datasets entry"):
        open_offline(run, seed=0)


def test_generated_plus_external_buffer_feeds_the_pretrain_sampler(tmp_path, monkeypatch):
    from pia.pipeline.pretrain import sequence_sampler

    monkeypatch.chdir(tmp_path)
    write_dataset(tmp_path / "ac", episodes=4)
    run_dir = tmp_path / "run"
    sizes = ["--buffer.episodes", "1", "--buffer.num_envs", "1", "--buffer.max_episode_steps", "40"]
    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(run_dir),
                     "--buffer.sim_tracks", *sizes, "--buffer.datasets", "ac:0.5"])  # fmt: skip
    assert code == 0  # the user's track needs no track file: _check_tracks lets it through
    run = RunDir(run_dir)
    cfg = run.load_config()
    generated, external = json.loads(run.buffer_path.read_text())["datasets"]
    assert generated["path"] == "datasets/ode-redwood" and "external" not in generated
    assert external.pop("fingerprint").startswith("sha256:")
    assert external == {"path": str(tmp_path / "ac"), "external": True, "source": "target",
                        "track": USER_TRACK, "dynamics": "assetto_corsa", "fraction": 0.5,
                        "episodes": 4, "transitions": 48}  # fmt: skip

    vocab = track_vocab(cfg)
    assert vocab == sorted(["redwood", USER_TRACK])
    offline = open_offline(run, cfg.seed)
    assert [d.num_episodes for d in offline] == [1, 2]
    sampler = sequence_sampler(offline, cfg, horizon=3)
    batch = sampler.sample(np.random.default_rng(0), 256)
    drawn = set(zip(batch["track_id"].tolist(), batch["source_id"].tolist(), strict=True))
    assert drawn == {
        (vocab.index("redwood"), SOURCES.index("ode")),
        (vocab.index(USER_TRACK), SOURCES.index("target")),
    }


def test_ode_datasets_take_an_identified_parameter_file(tmp_path):
    """--buffer.ode_params: the ODE dataset is generated with the file's car (its digest in
    the manifest, not the nominal F3's); a file that is not one is refused before any work."""
    from pia.dynamics.ode import OdeDynamics
    from pia.store import Dataset
    from pia.sysid.params_file import load_car_params

    params = Path(__file__).resolve().parents[1] / "reference" / "sysid_f3_identified.json"
    run_dir = tmp_path / "run"
    sizes = ["--buffer.episodes", "1", "--buffer.num_envs", "1", "--buffer.max_episode_steps", "20"]
    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(run_dir),
                     "--buffer.sim_tracks", *sizes,
                     "--buffer.ode_params", str(params)])  # fmt: skip
    assert code == 0
    meta = Dataset.open(run_dir / "datasets" / "ode-redwood").meta
    identified = OdeDynamics(load_car_params(params)).params_digest()
    assert meta.dynamics_digest == identified != OdeDynamics().params_digest()

    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "something else"}')
    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(tmp_path / "r2"),
                     "--buffer.ode_params", str(bad)])  # fmt: skip
    assert code == 2 and not (tmp_path / "r2").exists()


def test_sac_plus_driver_generator_builds_both_datasets_per_track(tmp_path):
    """`buffer.generator sac+driver`: per (source, track) the SAC dataset, the very one the
    'sac' generator makes (same seed, same fingerprint), and the driver's beside it."""
    common = ["--preset", "smoke", "--buffer.sac_steps", "60"]
    both, sac = tmp_path / "both", tmp_path / "sac"
    assert cli.main(["build-buffer", *common, "--run-dir", str(both),
                     "--buffer.generator", "sac+driver"]) == 0  # fmt: skip
    assert cli.main(["build-buffer", *common, "--run-dir", str(sac),
                     "--buffer.generator", "sac"]) == 0  # fmt: skip
    entries = json.loads((both / "buffer.json").read_text())["datasets"]
    assert [e["path"] for e in entries] == [
        "datasets/target-alder", "datasets/ode-redwood",
        "datasets/target-alder-driver", "datasets/ode-redwood-driver",
    ]  # fmt: skip
    sac_only = json.loads((sac / "buffer.json").read_text())["datasets"]
    assert [e["fingerprint"] for e in entries[:2]] == [e["fingerprint"] for e in sac_only]
    for entry in entries:
        meta = json.loads((both / entry["path"] / "manifest.json").read_text())["meta"]
        is_driver = entry["path"].endswith("-driver")
        assert meta["policy"].startswith("reference_driver") == is_driver
        assert entry["episodes"] == (2 if is_driver else entry["episodes"]) > 0
    assert len(open_offline(RunDir(both), 0, SOURCES)) == 4
