"""bench/device_check.py runs where no accelerator is (CPU), says so, and writes its figures:
the GPU check must not rot between the sessions that get a GPU."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # ~80 s of CPU, most of it compiling the five jitted functions it times
def test_device_check_runs_on_cpu_and_writes_its_figures(tmp_path):
    out = tmp_path / "dc.json"
    cmd = [sys.executable, str(ROOT / "bench" / "device_check.py"), "--preset", "tiny",
           "--repeats", "1", "--no-run", "--json", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    blob = json.loads(out.read_text())
    assert blob["platform"] == "cpu" and "no accelerator" in run.stdout
    assert blob["float32"]["param_dtypes"] == ["float32"]
    assert blob["float32"]["metric_dtypes"] == ["float32"]
    assert {"plan_ms/none", "plan_ms/tdmpc2"} <= set(blob["plan_ms"])
    assert blob["update_ms_batch1024"] > 0 and "run_slice" not in blob
