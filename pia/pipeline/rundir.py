"""The run directory: every artefact of one experiment in one place, so that rerunning the
same command resumes instead of starting over.

    RUN/config.json            resolved RunConfig (a rerun with another config is refused)
    RUN/datasets/<source>-<track>/   generated datasets (pia.store format)
    RUN/datasets/online-<track>/     B_online, written during finetuning
    RUN/buffer.json            the datasets of B_offline with their fractions
    RUN/checkpoints/           pretrain-latest, pretrained, finetune-latest (pia.checkpoint)
    RUN/episodes/finetune-0007.json  one summary per online episode (crash-consistent)
    RUN/metrics.jsonl          namespaced metric lines (train/..., episode/...)
    RUN/report/                Appendix E table (.md, .csv) and plots
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pia.pipeline.config import RunConfig


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} -> {b!r}"]


def write_json_atomic(path: Path, blob: Any) -> None:
    """Write JSON to a temporary file, fsync, then rename over `path` (never half-written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(blob, f, indent=2, sort_keys=True, default=float)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


@dataclass(frozen=True)
class RunDir:
    root: Path

    @property
    def config_path(self) -> Path:
        return self.root / "config.json"

    @property
    def datasets(self) -> Path:
        return self.root / "datasets"

    @property
    def buffer_path(self) -> Path:
        return self.root / "buffer.json"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def episodes(self) -> Path:
        return self.root / "episodes"

    @property
    def metrics_path(self) -> Path:
        return self.root / "metrics.jsonl"

    @property
    def report(self) -> Path:
        return self.root / "report"

    def dataset(self, source: str, track: str) -> Path:
        return self.datasets / f"{source}-{track}"

    def prepare(self, cfg: RunConfig) -> None:
        """Create the directory and record `cfg`; refuse to resume a run made with another
        config (the message lists the differing keys and the fix)."""
        self.root.mkdir(parents=True, exist_ok=True)
        if self.config_path.exists():
            old = json.loads(self.config_path.read_text())
            changes = _diff(old, json.loads(json.dumps(cfg.to_dict())))
            if changes:
                raise ValueError(
                    f"{self.root} holds a run with another configuration ("
                    + "; ".join(changes[:8])
                    + "). Use a new --run-dir, or the same options to resume."
                )
            return
        write_json_atomic(self.config_path, cfg.to_dict())

    def load_config(self) -> RunConfig:
        if not self.config_path.exists():
            raise FileNotFoundError(
                f"{self.config_path} not found: run `cli.py build-buffer` (or `run`) first"
            )
        return RunConfig.from_dict(json.loads(self.config_path.read_text()))

    def log(self, record: dict[str, Any]) -> None:
        """Append one metric line (namespaced keys), flushed at once."""
        self.root.mkdir(parents=True, exist_ok=True)
        line = json.dumps({"time": round(time.time(), 3), **record}, default=float)
        with open(self.metrics_path, "a") as f:
            f.write(line + "\n")
            f.flush()

    def read_metrics(self) -> list[dict[str, Any]]:
        if not self.metrics_path.exists():
            return []
        out = []
        for line in self.metrics_path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a crash: skip it
                continue
        return out
