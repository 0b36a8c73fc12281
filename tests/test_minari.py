"""Minari export/import (pia.interop.minari, `data export --format minari`, `data import`):
store -> Minari -> store is bit-identical on a dataset written by the SAC generator, the env
is recovered from the Minari spec, and imports are checked like `--buffer.datasets`.
Skipped when minari is not installed (the `minari` extra)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")

import cli  # noqa: E402
from pia.interop import minari as pm  # noqa: E402
from pia.store import Dataset, DatasetMeta, DatasetWriter  # noqa: E402


@pytest.fixture(scope="module")
def sac_dataset(tmp_path_factory) -> Path:
    """A small dataset of the SAC generator (`cli.py sac generate`, tiny preset, 80 steps)."""
    path = tmp_path_factory.mktemp("sac") / "oval_ode"
    argv = ["sac", "generate", str(path), "--track", "oval", "--preset", "tiny", "--steps", "80",
            "--num-envs", "2", "--max-episode-steps", "20", "--source", "ode"]  # fmt: skip
    assert cli.main(argv) == 0
    return path


def files(path: Path) -> dict[str, bytes]:
    """Every file of a store dataset but the (empty) writer lock, by name."""
    return {p.name: p.read_bytes() for p in sorted(path.iterdir()) if p.name != ".writer.lock"}


def test_round_trip_is_bit_identical_and_env_recovers(sac_dataset, tmp_path, capsys):
    import minari

    ds = Dataset.open(sac_dataset)
    assert ds.meta.policy == "sac" and ds.num_episodes >= 4
    root = tmp_path / "minari"
    argv = ["data", "export", str(sac_dataset), "--format", "minari", "--minari-root", str(root)]
    assert cli.main(argv) == 0
    mdir = root / "pia" / "oval-ode-v0"
    assert f"wrote Minari dataset {mdir}" in capsys.readouterr().out
    mds = minari.MinariDataset(mdir / "data")
    assert mds.id == "pia/oval-ode-v0"
    assert (mds.total_episodes, mds.total_steps) == (ds.num_episodes, ds.num_transitions)
    md = mds.storage.metadata
    assert md[pm.META_KEY]["track_id"] == "oval" and md[pm.META_KEY]["source_id"] == "ode"
    assert md[pm.META_KEY]["action_semantics"] == ds.meta.action_semantics
    assert md[pm.META_KEY]["obs_layout"] == ds.meta.obs_layout
    # Episode by episode, as Minari users read it.
    for i, ep in enumerate(mds.iterate_episodes()):
        want = ds.episode(i)
        np.testing.assert_array_equal(ep.observations, want["obs"])
        np.testing.assert_array_equal(ep.actions, want["action"])
        np.testing.assert_array_equal(ep.rewards, want["reward"])
        assert ep.terminations[-1] == want["terminated"] and ep.truncations[-1] == want["truncated"]
        assert not ep.terminations[:-1].any() and not ep.truncations[:-1].any()
    env = mds.recover_environment()
    assert env.spec.id == "pia/Racing-v0" and env.spec.kwargs["track"] == "oval"
    assert env.unwrapped.core.dynamics.params_digest() == ds.meta.dynamics_digest
    obs, _ = env.reset(seed=0)
    assert obs.shape == (ds.meta.obs_dim,)
    env.close()
    # Back into the store: every file bit-identical (manifest included).
    back = tmp_path / "back"
    assert cli.main(["data", "import", str(mdir), str(back)]) == 0
    assert f"{ds.num_episodes} episodes" in capsys.readouterr().out
    assert files(back) == files(sac_dataset)
    # The id works as the source too, in the Minari root.
    again = tmp_path / "again"
    assert (
        cli.main(["data", "import", "pia/oval-ode-v0", str(again), "--minari-root", str(root)]) == 0
    )
    assert files(again) == files(sac_dataset)


def write_small(path: Path, meta: DatasetMeta, lengths=(3, 5)) -> None:
    rng = np.random.default_rng(0)
    with DatasetWriter(path, meta) as w:
        for i, n in enumerate(lengths):
            obs = rng.standard_normal((n + 1, meta.obs_dim)).astype(np.float32)
            act = rng.uniform(-1, 1, (n, meta.act_dim)).astype(np.float32)
            w.add_episode(obs, act, rng.standard_normal(n).astype(np.float32), i == 0, i == 1)


def racing_meta(**changes) -> DatasetMeta:
    from pia.env.actions import ACTION_SEMANTICS
    from pia.env.observation import LAYOUT_NAME, OBS_DIM

    base = dict(obs_layout=LAYOUT_NAME, obs_dim=OBS_DIM, act_dim=3,
                action_semantics=ACTION_SEMANTICS, track_id="oval", source_id="target",
                dynamics="ode")  # fmt: skip
    return DatasetMeta(**{**base, **changes})


def test_import_refuses_what_buffer_datasets_refuses(tmp_path):
    """Source id, action semantics and layout are checked (pia.pipeline.buffer.check_external)
    before the store is written."""
    root = tmp_path / "minari"
    cases = {
        "sim": (racing_meta(source_id="carla"), "source_id 'carla'"),
        "abs": (racing_meta(action_semantics="absolute-v0"), "action semantics 'absolute-v0'"),
    }
    for tag, (meta, message) in cases.items():
        store = tmp_path / tag
        write_small(store, meta)
        mdir = pm.export_minari(store, f"pia/{tag}-v0", root)
        with pytest.raises(ValueError, match=message):
            pm.import_minari(mdir, tmp_path / f"{tag}-back")
        assert not (tmp_path / f"{tag}-back").exists()
        assert not list(tmp_path.glob(f".{tag}-back.*"))


def test_small_dataset_round_trip_and_refusals(tmp_path, capsys):
    store = tmp_path / "small"
    write_small(store, racing_meta())
    mdir = pm.export_minari(store, "pia/small-target-v0", tmp_path / "m")
    pm.import_minari(mdir, tmp_path / "back")
    assert files(tmp_path / "back") == files(store)
    with pytest.raises(ValueError, match="exists"):
        pm.import_minari(mdir, tmp_path / "back")
    with pytest.raises(ValueError, match="already exists"):  # Minari never overwrites
        pm.export_minari(store, "pia/small-target-v0", tmp_path / "m")
    with pytest.raises(FileNotFoundError, match="neither a Minari dataset"):
        pm.import_minari(tmp_path / "nowhere", tmp_path / "x")
    # A foreign Minari dataset (no pia metadata) is refused with the reason.
    blob = json.loads((mdir / "data" / "metadata.json").read_text())
    del blob[pm.META_KEY]
    (mdir / "data" / "metadata.json").write_text(json.dumps(blob))
    with pytest.raises(ValueError, match="pia_meta"):
        pm.import_minari(mdir, tmp_path / "y")


def test_export_of_a_track_load_track_cannot_build(tmp_path):
    store = tmp_path / "custom"
    write_small(store, racing_meta(track_id="my-own-track"))
    with pytest.raises(ValueError, match="--no-env"):
        pm.export_minari(store, None, tmp_path / "m")
    mdir = pm.export_minari(store, None, tmp_path / "m", with_env=False)
    assert mdir == tmp_path / "m" / "pia" / "my-own-track-target-v0"
    pm.import_minari(mdir, tmp_path / "back")
    assert files(tmp_path / "back") == files(store)


def test_open_external_dataset_caches_the_import(tmp_path):
    store = tmp_path / "s"
    write_small(store, racing_meta())
    assert pm.open_external_dataset(store) == store  # a store dataset: as it is
    mdir = pm.export_minari(store, "pia/ext-target-v0", tmp_path / "m")
    cached = pm.open_external_dataset(mdir, cache_dir=tmp_path / "cache")
    assert cached == tmp_path / "cache" / "pia__ext-target-v0"
    assert files(cached) == files(store)
    before = (cached / "manifest.json").stat().st_mtime_ns
    assert pm.open_external_dataset(mdir, cache_dir=tmp_path / "cache") == cached
    assert (cached / "manifest.json").stat().st_mtime_ns == before  # reused, not rewritten


def test_buffer_datasets_takes_a_minari_dataset(tmp_path, monkeypatch):
    from pia.pipeline.buffer import external_datasets
    from pia.pipeline.config import BufferConfig

    store = tmp_path / "s"
    write_small(store, racing_meta())
    mdir = pm.export_minari(store, "pia/ext-target-v0", tmp_path / "m")
    monkeypatch.setenv(pm.CACHE_ENV, str(tmp_path / "cache"))
    (ext,) = external_datasets(BufferConfig(datasets=(f"{mdir}:0.5",)))
    assert ext.path == (tmp_path / "cache" / "minari" / "pia__ext-target-v0").resolve()
    assert ext.fraction == 0.5 and files(ext.path) == files(store)
