"""build-buffer's `--jobs`: datasets generated in worker processes are the datasets the
sequential build writes, and a dataset that fails in a worker is named, with the others'
data kept."""

import pytest

from pia.pipeline.buffer import build_buffer, dataset_specs
from pia.pipeline.config import presets
from pia.pipeline.rundir import RunDir
from pia.store import Dataset
from pia.track import BUILTIN_SPLITS


def _smoke():
    return presets(list(BUILTIN_SPLITS["15T"]), list(BUILTIN_SPLITS["Test"]))["smoke"]


def _build(root, jobs):
    cfg = _smoke()
    run = RunDir(root, cfg.method)
    run.prepare(cfg)
    return run, build_buffer(run, cfg, jobs=jobs)


def test_datasets_made_in_two_processes_equal_the_sequential_ones(tmp_path):
    cfg = _smoke()
    assert len(dataset_specs(cfg.buffer)) == 2
    _, one = _build(tmp_path / "one", jobs=1)
    _, two = _build(tmp_path / "two", jobs=2)
    assert one == two  # paths, sources, episodes, transitions and content fingerprints
    for entry in one:  # and the stored arrays byte for byte
        for field in sorted((tmp_path / "one" / entry["path"]).glob("*.npy")):
            other = tmp_path / "two" / entry["path"] / field.name
            assert field.read_bytes() == other.read_bytes(), field.name


def test_a_dataset_failing_in_a_worker_is_named_and_the_other_is_kept(tmp_path):
    cfg = _smoke()
    run = RunDir(tmp_path / "run", cfg.method)
    run.prepare(cfg)
    first, second = (run.datasets / s.name for s in dataset_specs(cfg.buffer))
    second.parent.mkdir(parents=True, exist_ok=True)
    second.write_text("not a dataset folder")  # the worker cannot write there
    with pytest.raises(RuntimeError, match=f"dataset {second}: generation failed"):
        build_buffer(run, cfg, jobs=2)
    assert Dataset.open(first).num_episodes == cfg.buffer.episodes  # the other one finished
    assert not run.buffer_path.exists()  # no B_offline listing from a partial build
    assert second.read_text() == "not a dataset folder"  # nothing overwritten


def test_jobs_flag_is_checked_before_work(tmp_path, capsys):
    import cli

    code = cli.main(["build-buffer", "--preset", "smoke", "--run-dir", str(tmp_path / "r"),
                     "--jobs", "-1"])  # fmt: skip
    assert code != 0 and "--jobs -1: give 0" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
