"""pia.golden.files: one sidecar schema that every committed golden file follows, a writer
whose files read back exactly, a regen that leaves identical files alone and refuses to
change a committed array without --accept-changes, and the check of a foreign
implementation's arrays (`cli.py golden SET --actual DIR`)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import cli
from pia import golden
from pia.golden.files import regen_file


def _file(scale: float = 1.0, description: str = "a test file") -> golden.GoldenFile:
    rng = np.random.default_rng(0)
    return golden.GoldenFile(
        path="demo/one",
        description=description,
        arrays={"in/x": rng.normal(size=(4, 3)), "y": scale * rng.normal(size=(4, 2))},
        inputs=("in/x",),
        tolerances={"y": golden.tolerance(1e-9, 0.0, "m", "float64 test")},
        case={"seed": 0},
        array_info={"y": {"unit": "m", "axes": ["row", "col"]}},
    )


def test_written_file_reads_back_exactly_with_a_schema_sidecar(tmp_path):
    gf = _file()
    golden.write(gf, "demo", tmp_path)
    meta, arrays = golden.load("demo/one", tmp_path)
    assert list(meta) == list(golden.SIDECAR_FIELDS)
    golden.validate(meta, arrays)
    assert meta["schema"] == golden.SCHEMA and meta["file"] == "demo/one.npz"
    assert meta["generator"] == "pia.golden.demo" and meta["inputs"] == ["in/x"]
    assert meta["regen"] == "python cli.py golden demo --regen"
    assert {"python", "numpy", "jax", "cpu"} <= set(meta["versions"]) and meta["git_commit"]
    assert meta["arrays"]["y"] == {"shape": [4, 2], "dtype": "float64", "unit": "m",
                                   "axes": ["row", "col"]}  # fmt: skip
    for k, v in gf.arrays.items():
        assert golden.identical(arrays[k], v)
    assert (tmp_path / "demo/one.npz").stat().st_mode & 0o777 == 0o644


def test_regen_leaves_identical_files_alone_and_refuses_changed_arrays(tmp_path):
    assert regen_file(_file(), "demo", tmp_path) == ("new", "2 arrays")
    npz, sidecar = tmp_path / "demo/one.npz", tmp_path / "demo/one.json"
    before = npz.read_bytes(), sidecar.read_bytes()
    assert regen_file(_file(), "demo", tmp_path)[0] == "unchanged"
    assert (npz.read_bytes(), sidecar.read_bytes()) == before
    # only the sidecar's content changes: the arrays' file stays byte for byte
    assert regen_file(_file(description="new words"), "demo", tmp_path)[0] == "sidecar"
    assert npz.read_bytes() == before[0]
    assert json.loads(sidecar.read_text())["description"] == "new words"
    # a changed array is refused, named, measured against the tolerance, and not written
    status, detail = regen_file(_file(scale=1.0 + 1e-6), "demo", tmp_path)
    assert status == "refused" and "arrays not identical: ['y']" in detail
    assert "golden/demo/one.npz: y: 8 of 8 values out of tolerance" in detail
    assert npz.read_bytes() == before[0]
    assert (
        regen_file(_file(scale=2.0), "demo", tmp_path, dry_run=True, accept_changes=True)[0]
        == "changed"
        and npz.read_bytes() == before[0]
    )
    assert regen_file(_file(scale=2.0), "demo", tmp_path, accept_changes=True)[0] == "changed"
    assert golden.identical(golden.load("demo/one", tmp_path)[1]["y"], _file(2.0).arrays["y"])


def test_keep_arrays_rewrites_only_the_sidecar_of_arrays_within_the_new_tolerance(tmp_path):
    """On another CPU the regenerated arrays differ in the last bits: with a new tolerance
    that covers them, --keep-arrays writes the sidecar and keeps the committed arrays and
    their writer's provenance; beyond it, or with the old tolerance, it refuses."""
    regen_file(_file(), "demo", tmp_path)
    npz, sidecar = tmp_path / "demo/one.npz", tmp_path / "demo/one.json"
    arrays_before, meta_before = npz.read_bytes(), json.loads(sidecar.read_text())
    nudged = _file(scale=1.0 + 1e-12)  # within 1e-9: unchanged, nothing to write
    assert regen_file(nudged, "demo", tmp_path, keep_arrays=True)[0] == "unchanged"
    assert json.loads(sidecar.read_text()) == meta_before
    moved = _file(scale=1.0 + 1e-6)  # beyond 1e-9
    assert regen_file(moved, "demo", tmp_path, keep_arrays=True)[0] == "refused"
    wider = {"y": golden.tolerance(1e-4, 0.0, "m", "measured on two CPUs")}
    moved = golden.GoldenFile(**{**moved.__dict__, "tolerances": wider})
    assert regen_file(moved, "demo", tmp_path, keep_arrays=True, dry_run=True)[0] == "sidecar"
    assert json.loads(sidecar.read_text()) == meta_before
    status, detail = regen_file(moved, "demo", tmp_path, keep_arrays=True)
    assert status == "sidecar" and "committed arrays and provenance kept" in detail, detail
    assert npz.read_bytes() == arrays_before
    meta = json.loads(sidecar.read_text())
    assert meta["tolerances"]["y"]["atol"] == 1e-4
    assert {k: meta[k] for k in ("git_commit", "created", "versions")} == {
        k: meta_before[k] for k in ("git_commit", "created", "versions")
    }
    golden.validate(meta, golden.load("demo/one", tmp_path)[1])
    # an added array cannot be kept out of the committed file: refused, nothing written
    more = golden.GoldenFile(**{**moved.__dict__, "arrays": {**moved.arrays, "z": np.ones(2)}})
    assert regen_file(more, "demo", tmp_path, keep_arrays=True)[0] == "refused"
    assert json.loads(sidecar.read_text()) == meta and npz.read_bytes() == arrays_before


def test_regen_reports_refusals_and_stale_files(tmp_path):
    golden.write(_file(), "demo", tmp_path)
    golden.write(golden.GoldenFile(**{**_file().__dict__, "path": "demo/old"}), "demo", tmp_path)
    lines = []
    status = golden.regen([("demo", lambda: [_file(scale=3.0)])], tmp_path, out=lines.append)
    assert status == 1
    assert any(line.startswith("refused   golden/demo/one.npz") for line in lines), lines
    assert any(line.startswith("stale     golden/demo/old.npz") for line in lines), lines


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m: m.pop("created"), r"lacks \['created'\]"),
        (lambda m: m.update(tolerance={}), r"unknown fields \['tolerance'\]"),
        (lambda m: m.update(schema="pia-golden-ode-v1"), "schema 'pia-golden-ode-v1'"),
        (lambda m: m["tolerances"].pop("y"), r"outputs \['y'\] have no tolerance"),
        (lambda m: m["tolerances"].update(z=m["tolerances"]["y"]), "'z' names no array"),
        (lambda m: m["tolerances"]["y"].pop("reason"), r"lacks \['reason'\]"),
        (lambda m: m["arrays"]["y"].update(shape=[4, 3]), r"arrays \['y'\] differ"),
    ],
)
def test_validate_names_what_is_wrong(tmp_path, change, message):
    golden.write(_file(), "demo", tmp_path)
    meta, arrays = golden.load("demo/one", tmp_path)
    change(meta)
    with pytest.raises(ValueError, match=message):
        golden.validate(meta, arrays)


def test_every_committed_golden_file_follows_the_schema():
    seen = set()
    for name in golden.SETS:
        files = golden.committed(name)
        assert files, f"golden/{name}/ is empty"
        for rel in files:
            meta, arrays = golden.load(rel)
            golden.validate(meta, arrays)
            assert meta["set"] == name and meta["file"] == f"{rel}.npz", rel
            assert meta["generator"] == f"pia.golden.{name}"
            seen.add(rel.split("/")[0])
    assert seen == set(golden.SETS)


def test_a_foreign_implementation_is_checked_file_by_file(tmp_path, capsys):
    """A port writes its outputs under the golden file's relative path; the check compares
    what it provides and lists what it does not."""
    meta, arrays = golden.load("track/hazel_queries")
    port = {k: v for k, v in arrays.items() if k.startswith(("project_", "ray_"))}
    (tmp_path / "track").mkdir()
    np.savez(tmp_path / "track/hazel_queries.npz", **port)
    assert cli.main(["golden", "track", "--actual", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "ok golden/track/hazel_queries.npz (5 entries)" in out
    assert "not provided: contains, heading_at_rad" in out
    port["ray_distances_m"][3, 5] += 0.01  # 1 cm on the forward ray of pose 3
    np.savez(tmp_path / "track/hazel_queries.npz", **port)
    assert cli.main(["golden", "track", "--actual", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert (
        "golden/track/hazel_queries.npz: ray_distances_m: 1 of 616 values out of tolerance "
        "(|diff| <= 0.005 + 0 |golden| m); first at index (3, 5) (pose 3, ray 5)" in out
    ), out
    shutil.rmtree(tmp_path / "track")
    assert cli.main(["golden", "track", "--actual", str(tmp_path)]) == 1
    assert "no file of golden/track/ has a twin" in capsys.readouterr().out


def test_keep_arrays_and_accept_changes_are_refused_together(capsys):
    assert cli.main(["golden", "sac", "--regen", "--accept-changes", "--keep-arrays"]) != 0
    assert "give one" in capsys.readouterr().err
    assert cli.main(["golden", "--keep-arrays"]) != 0  # without --regen
