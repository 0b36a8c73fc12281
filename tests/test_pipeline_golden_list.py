"""`cli.py golden` names every golden set in the port's order, each with its generator
module, its folder, its tests and a row in golden/README.md and reference/porting.md."""

import importlib
import re
from pathlib import Path

import cli
from pia import golden

ROOT = Path(__file__).resolve().parents[1]


def test_every_golden_set_has_a_generator_a_folder_tests_and_docs(capsys):
    assert list(golden.SETS) == ["track", "ode", "target", "env", "tdmpc2", "fowm", "iql", "sac"]
    readme = (ROOT / "golden" / "README.md").read_text()
    porting = (ROOT / "reference" / "porting.md").read_text()
    for name, s in golden.SETS.items():
        assert callable(importlib.import_module(s.module).build), name
        assert (ROOT / "golden" / name).is_dir(), name
        assert all((ROOT / t).is_file() for t in s.tests), s.tests
        assert f"`{name}/`" in readme, f"golden/README.md has no row for {name}"
        # porting.md names the folder: golden/ode/, or golden/{tdmpc2,fowm,iql}/
        assert re.search(rf"golden/({name}|\{{[a-z0-9,]*\b{name}\b[a-z0-9,]*\}})/", porting), name
    assert not list((ROOT / "reference").glob("golden_*.py")), "one regen entry: cli.py golden"
    assert cli.main(["golden"]) == 0  # lists, writes nothing
    out = capsys.readouterr().out
    for name in golden.SETS:
        assert f"golden/{name}/: " in out and f"module pia.golden.{name}" in out
    assert "nothing written" in out


def test_unknown_sets_and_stray_flags_are_refused(capsys):
    assert cli.main(["golden", "nope"]) == 2
    assert "unknown golden set(s) ['nope']" in capsys.readouterr().err
    assert cli.main(["golden", "ode", "--dry-run"]) == 2
    assert "go with --regen" in capsys.readouterr().err
