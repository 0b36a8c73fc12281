"""Faults and bad input of the store (reference/faults.md, "Store"): damaged files and
manifests, directories that are not quite datasets, failing writes, odd input values. Each
must be refused with an error naming the file (or argument), or recovered without changing
a committed byte; a refusal changes nothing on disk."""

from __future__ import annotations

import errno
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_store_helpers import OBS_DIM, episode, meta, write

from pia.store import Dataset, DatasetWriter, TransitionSampler, field_table, subsample
from pia.store.schema import DatasetError, write_manifest

FIELD_FILES = [s.file for s in field_table(meta())]
LENGTHS = [5] * 10


def snapshot(path: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir()) if p.is_file()}


def cli_info(*args: str) -> int:
    spec = importlib.util.spec_from_file_location(
        "cli", Path(__file__).resolve().parents[1] / "cli.py"
    )
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    return cli.main(["data", "info", *args])


def assert_episodes(path: Path, lengths: list[int], seed: int = 0) -> None:
    ds = Dataset.open(path, verify=True)
    assert ds.num_episodes == len(lengths)
    for i, n in enumerate(lengths):
        for got, want in zip(
            (ds.episode(i)[k] for k in ("obs", "action", "reward")),
            episode(0, i, n, seed),
            strict=True,
        ):
            np.testing.assert_array_equal(got, want, err_msg=f"episode {i}")


def refused_everywhere(path: Path, match: str, capsys) -> None:
    """Dataset.open, DatasetWriter and `data info` all refuse, naming `match`; nothing on disk
    changes."""
    before = snapshot(path)
    with pytest.raises(DatasetError, match=match):
        Dataset.open(path)
    with pytest.raises(DatasetError, match=match):
        DatasetWriter(path, meta())
    capsys.readouterr()
    assert cli_info(str(path)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(path) in err, err
    after = snapshot(path)
    after.pop(".writer.lock", None), before.pop(".writer.lock", None)
    assert after == before, "a refused open changed the directory"


# ---- 1. damaged field files: the writer validates like the reader ------------------------


@pytest.mark.parametrize("name", FIELD_FILES)
def test_writer_refuses_a_truncated_field_file_instead_of_zero_filling_it(tmp_path, name, capsys):
    path = write(tmp_path / "d", LENGTHS)
    size = os.path.getsize(path / name)
    os.truncate(path / name, 128 + (size - 128) // 2)
    refused_everywhere(
        path, rf"{name}: truncated, \d+ bytes on disk, the manifest commits \d+", capsys
    )


def test_writer_refuses_a_header_with_fewer_rows_than_committed(tmp_path, capsys):
    path = write(tmp_path / "d", LENGTHS)
    np.save(path / "reward.npy", np.load(path / "reward.npy")[:-1])
    refused_everywhere(path, "reward.npy: has 49 rows, manifest commits 50", capsys)


def test_writer_refuses_a_missing_field_file_and_creates_nothing(tmp_path, capsys):
    path = write(tmp_path / "d", LENGTHS)
    (path / "action.npy").unlink()
    refused_everywhere(path, "action.npy: missing", capsys)
    assert not (path / "action.npy").exists()


def test_a_header_of_another_length_is_refused(tmp_path, capsys):
    """A valid .npy whose header is 192 bytes: the data would be read from the wrong place
    by a reader that trusted the store's documented 128."""
    path = write(tmp_path / "d", LENGTHS)
    arr = np.load(path / "obs.npy")
    text = f"{{'descr': '<f4', 'fortran_order': False, 'shape': {arr.shape}, }}"
    body = text.ljust(192 - 10 - 1).encode() + b"\n"
    header = b"\x93NUMPY\x01\x00" + len(body).to_bytes(2, "little") + body
    (path / "obs.npy").write_bytes(header + arr.tobytes())
    np.testing.assert_array_equal(np.load(path / "obs.npy"), arr)  # a valid .npy file
    refused_everywhere(path, "obs.npy: .npy header is 192 bytes, the store writes 128", capsys)


# ---- 2. field files without a manifest ---------------------------------------------------


@pytest.mark.parametrize("keep", [FIELD_FILES, ["obs.npy"]])
def test_writer_refuses_field_files_without_a_manifest(tmp_path, keep):
    path = write(tmp_path / "d", LENGTHS)
    (path / "manifest.json").unlink()
    for name in set(FIELD_FILES) - set(keep):
        (path / name).unlink()
    before = snapshot(path)
    with pytest.raises(DatasetError, match=r"holds field files \[.*'obs.npy'.*\] but no "):
        DatasetWriter(path, meta())
    with pytest.raises(DatasetError, match="delete those files first"):
        DatasetWriter(path, meta())
    assert snapshot(path) == before
    for name in keep:  # starting over on purpose
        (path / name).unlink()
    write(path, [3])
    assert_episodes(path, [3])


# ---- 3. the rest of the open/resume path -------------------------------------------------


def test_bytes_past_the_committed_rows_are_scratch_and_discarded(tmp_path):
    """As a crash between writing an episode's rows and committing the manifest leaves them."""
    path = write(tmp_path / "d", LENGTHS)
    with open(path / "obs.npy", "ab") as f:
        f.write(np.ones((7, OBS_DIM), np.float32).tobytes() + b"xyz")
    assert_episodes(path, LENGTHS)
    with DatasetWriter(path, meta(), chunk_transitions=4) as w:
        w.add_episode(*episode(0, 10, 6, 0), terminated=False, truncated=True)
    assert_episodes(path, [*LENGTHS, 6])
    assert np.load(path / "obs.npy").shape == (sum(LENGTHS) + 6 + 11, OBS_DIM)


def test_a_header_promising_more_than_the_file_holds_past_the_commit_is_scratch(tmp_path):
    """Only the committed prefix matters: a header row count beyond the file (but not into
    the committed rows) is accepted by readers and corrected by the writer."""
    path = write(tmp_path / "d", LENGTHS)
    arr = np.load(path / "obs.npy")
    with open(path / "obs.npy", "r+b") as f:
        header = {"descr": "<f4", "fortran_order": False, "shape": (len(arr) + 9, OBS_DIM)}
        np.lib.format.write_array_header_1_0(f, header)
    assert os.path.getsize(path / "obs.npy") == 128 + arr.nbytes
    assert_episodes(path, LENGTHS)
    with DatasetWriter(path, meta()) as w:
        w.add_episode(*episode(0, 10, 2, 0), terminated=False, truncated=True)
    assert_episodes(path, [*LENGTHS, 2])


def test_a_stale_lock_of_a_dead_writer_does_not_block(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT);"
            "fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(60)",
            str(path / ".writer.lock"),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout.readline().strip() == "locked"
    with pytest.raises(RuntimeError, match="another DatasetWriter"):
        DatasetWriter(path, meta())
    child.kill()
    child.wait()
    with DatasetWriter(path, meta()) as w:  # the kernel dropped the dead process's lock
        w.add_episode(*episode(0, 10, 4, 0), terminated=True, truncated=False)
    assert_episodes(path, [*LENGTHS, 4])


def test_a_lock_path_that_is_a_directory_is_named(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    (path / ".writer.lock").unlink()
    (path / ".writer.lock").mkdir()
    with pytest.raises(DatasetError, match=r"\.writer\.lock: cannot open"):
        DatasetWriter(path, meta())


def test_a_crash_while_creating_is_recovered_by_the_next_writer(tmp_path):
    """The manifest is written first (no rows committed), then the files: whatever a crash
    leaves of them is recreated, since nothing in them can be committed."""
    path = tmp_path / "d"
    DatasetWriter(path, meta())._release()  # a writer that died right after creating
    (path / "obs.npy").unlink()
    os.truncate(path / "action.npy", 0)
    (path / "reward.npy").write_bytes(b"garbage")
    with pytest.raises(FileNotFoundError, match="obs.npy: missing .*a DatasetWriter recreates"):
        Dataset.open(path)
    write(path, [4, 2])
    assert_episodes(path, [4, 2])


def test_a_temp_manifest_left_by_a_crash_in_the_first_commit_is_discarded(tmp_path):
    path = tmp_path / "d"
    path.mkdir()
    (path / ".manifest.abc123.tmp").write_text('{"format": "pia-sto')
    (path / ".writer.lock").touch()
    write(path, [3])
    assert_episodes(path, [3])
    assert not list(path.glob(".manifest.*"))


def test_a_path_that_is_a_file_is_named(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(DatasetError, match="f: exists and is not a directory"):
        DatasetWriter(tmp_path / "f", meta())


# ---- 4. corrupt or odd manifests ---------------------------------------------------------


def _edit(blob: dict, key: str, value) -> dict:
    out = json.loads(json.dumps(blob))
    where, _, leaf = key.rpartition(".")
    node = out
    for part in filter(None, where.split(".")):
        node = node[part]
    if value is _DELETE:
        del node[leaf]
    else:
        node[leaf] = value
    return out


_DELETE = object()
_MANIFEST_CASES = [
    # (edit, expected message)
    (lambda b: [1, 2], "must hold a JSON object, holds a list"),
    (lambda b: "text", "must hold a JSON object, holds a str"),
    (lambda b: _edit(b, "meta", None), "bad meta: manifest meta must be a JSON object, got None"),
    (lambda b: _edit(b, "meta", [1]), "bad meta: manifest meta must be a JSON object"),
    (lambda b: _edit(b, "commit", "3"), "commit must be an int >= 0, got '3'"),
    (lambda b: _edit(b, "commit", 2.5), "commit must be an int >= 0, got 2.5"),
    (lambda b: _edit(b, "commit", True), "commit must be an int >= 0, got True"),
    (lambda b: _edit(b, "commit", -1), "commit must be an int >= 0, got -1"),
    (lambda b: _edit(b, "commit", None), "commit must be an int >= 0, got None"),
    (lambda b: _edit(b, "counts", [10, 50]), "counts must be"),
    (lambda b: _edit(b, "counts", None), "counts must be"),
    (lambda b: _edit(b, "counts.episodes", 10.0), "counts must be"),
    (lambda b: _edit(b, "counts.episodes", "10"), "counts must be"),
    (lambda b: _edit(b, "counts.transitions", True), "counts must be"),
    (lambda b: _edit(b, "counts.observations", _DELETE), "counts must be"),
    (lambda b: _edit(b, "counts.extra", 1), "counts must be"),
    (lambda b: _edit(b, "counts.episodes", 11), r"counts.observations 60 != "),
    (lambda b: _edit(b, "counts.episodes", 51), "impossible counts"),
    (lambda b: _edit(b, "schema_version", True), "schema_version True"),
    (lambda b: _edit(b, "schema_version", "1"), "schema_version '1'"),
    (lambda b: _edit(b, "format", None), "format is None"),
    (lambda b: _edit(b, "fields", 3), "fields must be a list, got int"),
    (lambda b: _edit(b, "fields", None), "fields must be a list, got NoneType"),
    (lambda b: _edit(b, "fields", ["obs"]), "field 'obs' is None"),
    (lambda b: _edit(b, "fields", [*b["fields"], b["fields"][0]]), "unexpected fields"),
    (lambda b: _edit(b, "meta.seed", "3"), "DatasetMeta.seed must be an int, got '3'"),
    (lambda b: _edit(b, "meta.seed", 3.0), "DatasetMeta.seed must be an int, got 3.0"),
    (lambda b: _edit(b, "meta.obs_dim", "6"), "DatasetMeta.obs_dim must be a positive int"),
    (lambda b: _edit(b, "meta.obs_dim", True), "DatasetMeta.obs_dim must be a positive int"),
    (lambda b: _edit(b, "meta.surface", 1), "DatasetMeta.surface must be a string, got 1"),
    (lambda b: _edit(b, "meta.policy", None), "DatasetMeta.policy must be a string"),
    (lambda b: _edit(b, "meta.extra", []), r"DatasetMeta.extra must be a dict, got \[\]"),
    (lambda b: _edit(b, "meta.track_id", None), "track_id must be a non-empty string"),
    (lambda b: _edit(b, "meta.color", "red"), r"unknown fields \['color'\]"),
    (lambda b: _edit(b, "meta.obs_layout", _DELETE), r"lacks fields \['obs_layout'\]"),
    (lambda b: _edit(b, "notes", "hi"), r"unknown keys \['notes'\]"),
    (lambda b: _edit(b, "commit", _DELETE), r"missing keys \['commit'\]"),
    (lambda b: _edit(b, "checksums", _DELETE), "without the other"),
    (lambda b: _edit(b, "checksums", None), "checksums must be"),
    (lambda b: _edit(b, "checksums.algorithm", "md5"), "checksum algorithm 'md5'"),
    (lambda b: _edit(b, "checksums.block_bytes", 0), "block_bytes must be an int >= 1"),
    (lambda b: _edit(b, "checksums.blocks.obs", []), r"checksums.blocks\['obs'\] must be 1 "),
    (lambda b: _edit(b, "checksums.blocks.obs", ["x"]), r"checksums.blocks\['obs'\]"),
    (lambda b: _edit(b, "checksums.blocks.obs", [2**32]), r"checksums.blocks\['obs'\]"),
    (lambda b: _edit(b, "checksums.blocks.reward", _DELETE), "one list per field"),
    (lambda b: _edit(b, "meta.track_id", "SIM"), "does not match its manifest_crc32"),
    (lambda b: _edit(b, "commit", b["commit"] + 1), "does not match its manifest_crc32"),
    (lambda b: _edit(b, "manifest_crc32", "x"), "does not match its manifest_crc32"),
]


@pytest.mark.parametrize(("edit", "match"), _MANIFEST_CASES, ids=[m for _, m in _MANIFEST_CASES])
def test_odd_manifests_are_refused_naming_the_file(tmp_path, edit, match, capsys):
    path = write(tmp_path / "d", LENGTHS)
    good = json.loads((path / "manifest.json").read_text())
    (path / "manifest.json").write_text(json.dumps(edit(good)))
    refused_everywhere(path, f"manifest.json: .*{match}", capsys)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (b'{"commit": 1, "commit": 2}', "duplicate keys"),
        (b'{"commit": NaN}', "NaN is not valid JSON"),
        (b"\xff\xfe{}", "malformed JSON"),
        (b"", "malformed JSON"),
    ],
)
def test_manifests_that_are_not_plain_json_are_refused(tmp_path, text, match, capsys):
    path = write(tmp_path / "d", LENGTHS)
    (path / "manifest.json").write_bytes(text)
    refused_everywhere(path, f"manifest.json: .*{match}", capsys)


def test_a_manifest_that_is_a_directory_is_not_a_dataset(tmp_path):
    (tmp_path / "d" / "manifest.json").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="not a pia dataset"):
        Dataset.open(tmp_path / "d")
    with pytest.raises(FileNotFoundError, match="not a pia dataset"):
        DatasetWriter(tmp_path / "d", meta())


# ---- 5. failed appends and input casts ---------------------------------------------------


def test_a_writer_that_cannot_create_leaves_no_files(tmp_path, monkeypatch):
    import pia.store.writer as writer

    with pytest.raises(DatasetError, match="1 PiB"):
        DatasetWriter(tmp_path / "a", meta(), chunk_transitions=2**62)
    assert not (tmp_path / "a").exists()
    real, calls = os.ftruncate, []

    def full_disk(fd, size):
        calls.append(size)
        if len(calls) == 4:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, size)

    monkeypatch.setattr(writer.os, "ftruncate", full_disk)
    with pytest.raises(OSError, match="No space"):
        DatasetWriter(tmp_path / "b", meta())
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [".writer.lock"]
    monkeypatch.undo()
    write(tmp_path / "b", [3])
    assert_episodes(tmp_path / "b", [3])


@pytest.mark.parametrize("fail_at", [1, 2, 5, 9])
def test_a_failed_append_leaves_the_dataset_as_committed(tmp_path, monkeypatch, fail_at):
    import pia.store.writer as writer

    path = write(tmp_path / "d", LENGTHS)
    before = snapshot(path)
    real, calls = os.pwrite, []

    def flaky(fd, data, offset):
        calls.append(offset)
        if len(calls) == fail_at:
            real(fd, bytes(memoryview(data)[: len(data) // 2]), offset)  # a partial write
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data, offset)

    w = DatasetWriter(path, meta(), chunk_transitions=4, chunk_episodes=2)
    monkeypatch.setattr(writer.os, "pwrite", flaky)
    with pytest.raises(OSError, match="No space"):
        w.add_episode(*episode(0, 10, 30, 0), terminated=True, truncated=False)
    assert_episodes(path, LENGTHS)  # a reader sees exactly the committed dataset
    monkeypatch.undo()
    w.close()
    assert snapshot(path) == before, "a failed append changed the closed dataset"
    with DatasetWriter(path, meta()) as w:  # and the dataset takes the episode afterwards
        w.add_episode(*episode(0, 10, 30, 0), terminated=True, truncated=False)
    assert_episodes(path, [*LENGTHS, 30])


def test_a_commit_that_fails_after_the_manifest_landed_is_not_overwritten(tmp_path, monkeypatch):
    import pia.store.manifest as manifest

    path = write(tmp_path / "d", LENGTHS)
    w = DatasetWriter(path, meta(), durable=True)
    monkeypatch.setattr(manifest, "fsync_dir", lambda p: (_ for _ in ()).throw(OSError("EIO")))
    with pytest.raises(OSError, match="EIO"):
        w.add_episode(*episode(0, 10, 3, 0), terminated=True, truncated=False)
    monkeypatch.undo()
    assert w.counts.episodes == 11  # the replace had happened: episode 10 is committed
    w.add_episode(*episode(0, 11, 4, 0), terminated=True, truncated=False)
    w.close()
    assert_episodes(path, [*LENGTHS, 3, 4])


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (lambda o: o.astype(np.complex64), "complex64 refused"),
        (lambda o: o.astype(str), "refused"),
        (lambda o: o.astype(object), "object refused"),
        (
            lambda o: np.where(np.arange(len(o))[:, None] == 2, 1e39, o),
            "1e\\+39.* overflows float32",
        ),
        (lambda o: np.where(np.arange(len(o))[:, None] == 2, np.nan, o), "non-finite"),
    ],
)
def test_writer_refuses_inputs_it_cannot_store_exactly(tmp_path, bad, match):
    obs, action, reward = episode(0, 0, 5, 0)
    with DatasetWriter(tmp_path / "d", meta()) as w:
        with pytest.raises(DatasetError, match=f"obs: .*{match}"):
            w.add_episode(bad(obs.astype(np.float64)), action, reward, False, True)
        w.start_episode(obs[0])
        with pytest.raises(DatasetError, match=f"add_step 0: next_obs: .*{match}"):
            w.add_step(action[0], reward[0], bad(obs.astype(np.float64))[2])
        with pytest.raises(DatasetError, match="add_step 0: reward shape"):
            w.add_step(action[0], reward[:1], obs[1])
    assert Dataset.open(tmp_path / "d").num_episodes == 0


def test_allowed_casts_round_to_the_nearest_float32(tmp_path):
    obs, action, reward = episode(0, 0, 5, 0)
    obs64 = obs.astype(np.float64) + 1e-9  # not representable in float32
    with DatasetWriter(tmp_path / "d", meta()) as w:
        w.add_episode(obs64, action.astype(np.float16), np.arange(5) > 2, False, True)
        w.start_episode(np.arange(OBS_DIM))  # ints
        w.add_step(np.ones(3, np.int8), True, obs64[1])
        w.end_episode(terminated=np.bool_(True), truncated=False)
    ep0, ep1 = Dataset.open(tmp_path / "d").episode(0), Dataset.open(tmp_path / "d").episode(1)
    np.testing.assert_array_equal(ep0["obs"], obs64.astype(np.float32))
    np.testing.assert_array_equal(ep0["action"], action.astype(np.float16).astype(np.float32))
    np.testing.assert_array_equal(ep0["reward"], [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(ep1["obs"][0], np.arange(OBS_DIM, dtype=np.float32))
    assert ep1["reward"][0] == 1.0 and ep1["terminated"]


def test_live_episode_checks_each_step_and_survives_a_bad_flag(tmp_path):
    obs, action, reward = episode(0, 0, 3, 0)
    with DatasetWriter(tmp_path / "d", meta()) as w:
        w.start_episode(obs[0])
        with pytest.raises(DatasetError, match="add_step 0: action: 1 non-finite"):
            w.add_step(np.array([0.0, np.inf, 0.0]), reward[0], obs[1])
        for t in range(3):
            w.add_step(action[t], reward[t], obs[t + 1])
        with pytest.raises(DatasetError, match="terminated must be a bool"):
            w.end_episode(terminated=1, truncated=False)
        w.end_episode(terminated=True, truncated=False)  # the episode was kept
    assert_episodes(tmp_path / "d", [3])


def test_meta_is_normalised_as_it_reads_back_so_resuming_works(tmp_path):
    m = meta(extra={"sizes": (1, 2), 3: "x"}, seed=np.int64(4), obs_dim=np.int64(OBS_DIM))
    with DatasetWriter(tmp_path / "d", m) as w:
        w.add_episode(*episode(0, 0, 2, 0), terminated=True, truncated=False)
    with DatasetWriter(tmp_path / "d", m) as w:  # equal to the stored meta
        w.add_episode(*episode(0, 1, 2, 0), terminated=True, truncated=False)
    assert Dataset.open(tmp_path / "d").meta.extra == {"sizes": [1, 2], "3": "x"}
    with pytest.raises(ValueError, match="JSON-serialisable"):
        meta(extra={"x": float("nan")})
    with pytest.raises(TypeError, match="meta must be a DatasetMeta"):
        DatasetWriter(tmp_path / "e", {"obs_dim": 6})
    with pytest.raises(ValueError, match="chunk_transitions must be an int >= 1, got 2.5"):
        DatasetWriter(tmp_path / "e", meta(), chunk_transitions=2.5)


# ---- 6. checksums, refresh, samplers -----------------------------------------------------


def _flip(file: Path, offset: int, bit: int = 0) -> None:
    data = bytearray(file.read_bytes())
    data[offset] ^= 1 << bit
    file.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("name", "offset"),
    [("episode_terminated.npy", 128 + 2), ("episode_return.npy", 128 + 8 * 3 + 7)],
)
def test_bit_flips_in_episode_tables_fail_every_open(tmp_path, name, offset, capsys):
    path = write(tmp_path / "d", LENGTHS)
    _flip(path / name, offset)
    refused_everywhere(path, f"{name}: checksum mismatch in block 0", capsys)


def test_bit_flips_in_the_large_fields_fail_verify_also_after_an_append(tmp_path, capsys):
    path = write(tmp_path / "d", LENGTHS)
    _flip(path / "obs.npy", 128 + 24 * 17 + 5, bit=3)
    Dataset.open(path)  # structure intact: open alone cannot see it (reference/store.md)
    assert cli_info(str(path)) == 0
    with pytest.raises(DatasetError, match=r"obs.npy: checksum mismatch in block 0"):
        Dataset.open(path, verify=True)
    capsys.readouterr()
    assert cli_info("--verify", str(path)) == 2
    assert "obs.npy: checksum mismatch" in capsys.readouterr().err
    with DatasetWriter(path, meta()) as w:  # the writer keeps the old checksums: no laundering
        w.add_episode(*episode(0, 10, 2, 0), terminated=True, truncated=False)
    with pytest.raises(DatasetError, match="obs.npy: checksum mismatch"):
        Dataset.open(path).verify()


def test_blocks_name_the_damaged_rows(tmp_path):
    path = tmp_path / "d"
    with DatasetWriter(path, meta(), durable=False, checksum_block_bytes=100) as w:
        for i, n in enumerate(LENGTHS):
            w.add_episode(*episode(0, i, n, 0), terminated=False, truncated=True)
    assert len(json.loads((path / "manifest.json").read_text())["checksums"]["blocks"]["obs"]) == 15
    assert_episodes(path, LENGTHS)
    _flip(path / "reward.npy", 128 + 4 * 31)
    with pytest.raises(DatasetError, match=r"block 1 \(data bytes 100\.\.200, rows 25\.\.49\)"):
        Dataset.open(path, verify=True)


def test_datasets_without_checksums_open_and_get_them_on_resume(tmp_path, capsys):
    path = write(tmp_path / "d", LENGTHS)
    ds = Dataset.open(path)
    write_manifest(path, ds.meta, ds.counts, ds.commit)  # as written before checksums
    assert "checksums" not in json.loads((path / "manifest.json").read_text())
    assert Dataset.open(path).verify() is False
    assert cli_info("--verify", str(path)) == 0
    assert "checksums: none" in capsys.readouterr().out
    with DatasetWriter(path, meta()) as w:
        w.add_episode(*episode(0, 10, 2, 0), terminated=True, truncated=False)
    assert Dataset.open(path).verify() is True
    assert_episodes(path, [*LENGTHS, 2])


def test_refresh_refuses_a_dataset_replaced_under_a_reader(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    ds = Dataset.open(path)
    view = subsample(ds, 0.5, seed=0)
    for p in path.iterdir():
        p.unlink()
    write(path, [7] * 11)  # more episodes, but not the same ones
    with pytest.raises(DatasetError, match="changed under a reader .* rewritten"):
        view.refresh()
    for p in path.iterdir():
        p.unlink()
    write(path, [5] * 3)
    with pytest.raises(DatasetError, match="episodes 10 -> 3"):
        ds.refresh()


def test_refresh_refuses_damage_that_appears_while_open(tmp_path):
    path = write(tmp_path / "d", LENGTHS)
    ds = Dataset.open(path)
    with DatasetWriter(path, meta()) as w:
        w.add_episode(*episode(0, 10, 2, 0), terminated=True, truncated=False)
    os.truncate(path / "action.npy", 200)
    with pytest.raises(DatasetError, match="action.npy: truncated"):
        ds.refresh()


def test_samplers_refuse_a_dataset_given_twice_and_bad_counts(tmp_path):
    ds = Dataset.open(write(tmp_path / "d", LENGTHS))
    again = Dataset.open(tmp_path / "d" / ".." / "d")
    with pytest.raises(ValueError, match="10 episodes are given to the sampler twice"):
        TransitionSampler([ds, again])
    half = subsample(ds, 0.5, seed=1)
    with pytest.raises(ValueError, match="given to the sampler twice"):
        TransitionSampler([ds, half])
    rest = np.setdiff1d(np.arange(10), half.episode_idx)
    from pia.store import DatasetView

    TransitionSampler([half, DatasetView(ds, rest, "rest")])  # disjoint views are fine
    with pytest.raises(ValueError, match="n_step must be an int >= 1, got 2.5"):
        TransitionSampler(ds, n_step=2.5)
    with pytest.raises(ValueError, match="batch_size must be an int >= 1, got 4.0"):
        TransitionSampler(ds).sample(np.random.default_rng(0), 4.0)
    with pytest.raises(ValueError, match="must be a list of ids, got the string 'SIL'"):
        TransitionSampler(ds, track_vocab="SIL")


def test_samplers_on_an_empty_dataset_say_so(tmp_path):
    with DatasetWriter(tmp_path / "d", meta()):
        pass
    sampler = TransitionSampler(Dataset.open(tmp_path / "d"))
    with pytest.raises(ValueError, match="no episode with >= 1 transitions in"):
        sampler.sample(np.random.default_rng(0), 4)
