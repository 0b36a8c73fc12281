"""CLI smoke test: `cli.py data info` on small datasets."""

from __future__ import annotations

import json

import numpy as np
from test_store_helpers import episode, write

from pia.commands.data import run_info, summarize


class _Args:
    def __init__(self, paths, as_json=False):
        self.paths, self.json = [str(p) for p in paths], as_json


def test_data_info_prints_counts_tracks_sources_and_returns(tmp_path, capsys):
    write(tmp_path / "all" / "a", [5, 7, 9], tag=0, track="SIL", source="ode")
    write(tmp_path / "all" / "b", [4], tag=1, track="RBR", source="target")
    assert run_info(_Args([tmp_path / "all"])) == 0
    out = capsys.readouterr().out
    assert "episodes 3  steps 21" in out and "episodes 1  steps 4" in out
    assert "tracks ['RBR', 'SIL']" in out and "sources ['ode', 'target']" in out
    assert run_info(_Args([tmp_path / "all" / "a"], as_json=True)) == 0
    blob = json.loads(capsys.readouterr().out)[0]
    returns = [episode(0, i, n, 0)[2].sum(dtype=np.float64) for i, n in enumerate([5, 7, 9])]
    assert blob["return"]["mean"] == np.mean(returns)
    assert blob == summarize(tmp_path / "all" / "a")


def test_data_info_via_cli_main(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "cli", Path(__file__).resolve().parents[1] / "cli.py"
    )
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    write(tmp_path / "d", [3, 3])
    assert cli.main(["data", "info", str(tmp_path / "d")]) == 0
    assert "episodes 2  steps 6" in capsys.readouterr().out
