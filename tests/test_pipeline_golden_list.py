"""`cli.py golden` names every golden set (FOWM and IQL included), each with its generator
and a row in golden/README.md."""

from pathlib import Path

import cli
from pia.commands.golden import ROOT, SETS, generators


def test_every_golden_set_has_a_generator_and_a_readme_row(capsys):
    assert {"fowm", "iql"} <= set(SETS)
    assert [p.stem for p in generators()] == [f"golden_{name}" for name in SETS]
    readme = (ROOT / "golden" / "README.md").read_text()
    for name in SETS:
        assert f"reference/golden_{name}.py" in readme, name
        assert Path(ROOT / "golden" / name).is_dir(), name
    assert cli.main(["golden"]) == 0  # lists, writes nothing
    out = capsys.readouterr().out
    for name in ("fowm", "iql"):
        assert f"{name}: python reference/golden_{name}.py --regen -> golden/{name}/" in out
