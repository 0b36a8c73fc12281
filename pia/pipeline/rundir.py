"""The run directory: every artefact of one experiment in one place, so that rerunning the
same command resumes instead of starting over.

    RUN/config.json            resolved RunConfig (a rerun with another config is refused)
    RUN/datasets/<source>-<track>/   generated datasets (pia.store format)
    RUN/datasets/online-<track>/     B_online, written during finetuning
    RUN/buffer.json            the datasets of B_offline with their fractions, committed counts
                               and content fingerprints (pia.pipeline.fingerprint)
    RUN/checkpoints/           pretrain-latest, pretrained, finetune-latest (pia.checkpoint),
                               each recording the config and buffer digests it was made from
    RUN/episodes/finetune-0007.json  one summary per online episode (crash-consistent)
    RUN/metrics.jsonl          namespaced metric lines (train/..., episode/...)
    RUN/report/                Appendix E table (.md, .csv) and plots
    RUN/methods/<method>/      the other methods of Table 7 (`--method`, pia.pipeline.
                               methods): their checkpoints/, episodes/ and datasets/online-*;
                               'pia' (PIA-MBRL-ODE) keeps the top-level layout above
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pia.pipeline.config import RunConfig
from pia.pipeline.fingerprint import digest

_STAGE_FILES = ("buffer.json", "metrics.jsonl", "eval.json", "baselines.json")
_STAGE_DIRS = ("datasets", "checkpoints", "episodes", "report", "methods")


def config_digest(cfg: RunConfig) -> str:
    """sha256 of the config as config.json records it (without `method`: every method of an
    experiment shares it); stage outputs carry it."""
    return digest(json.loads(json.dumps(cfg.experiment_dict())))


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
    method: str = "pia"
    """Whose stage outputs `checkpoints`, `episodes` and `online` name (pia.pipeline.methods);
    the config, datasets, buffer.json, metrics and report are the experiment's."""

    def for_method(self, method: str) -> RunDir:
        return RunDir(self.root, method)

    @property
    def stage_root(self) -> Path:
        """The folder of this method's checkpoints/episodes: RUN for 'pia', else
        RUN/methods/<method>."""
        return self.root if self.method == "pia" else self.root / "methods" / self.method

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
        return self.stage_root / "checkpoints"

    @property
    def episodes(self) -> Path:
        return self.stage_root / "episodes"

    @property
    def metrics_path(self) -> Path:
        return self.root / "metrics.jsonl"

    @property
    def report(self) -> Path:
        return self.root / "report"

    def online(self, track: str) -> Path:
        """B_online of this method's finetuning on `track`."""
        return self.stage_root / "datasets" / f"online-{track}"

    def prepare(self, cfg: RunConfig) -> None:
        """`check(cfg)`, then create the directory and record `cfg` in config.json."""
        self.check(cfg)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ValueError(f"--run-dir {self.root}: cannot create it ({err})") from None
        self.check_writable()
        if not self.config_path.exists():
            write_json_atomic(self.config_path, cfg.experiment_dict())

    def config_changes(self, cfg: RunConfig) -> list[str]:
        """The keys where config.json differs from `cfg` ("key: old -> new"); [] when they
        agree or there is no config.json yet."""
        if not self.config_path.exists():
            return []
        old = self.read_json(self.config_path)
        old.pop("method", None)  # (never written; a hand-made config.json may carry it)
        return _diff(old, json.loads(json.dumps(cfg.experiment_dict())))

    def check(self, cfg: RunConfig) -> None:
        """Refuse, before any work and without writing, a run directory that `cfg` cannot
        resume: a file in its place, a config.json that is unreadable or differs from `cfg`
        (the message lists the differing keys), stage outputs without a config.json, or a
        stage output recorded under another configuration."""
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"--run-dir {self.root} is a file, not a directory: choose another")
        if not self.root.exists():
            return
        if not self.config_path.exists():
            outputs = self.stage_outputs()
            if outputs:
                raise ValueError(
                    f"{self.root} holds stage outputs ({', '.join(outputs)}) but no "
                    "config.json, so nothing says which configuration made them: restore "
                    "config.json, or use a new --run-dir"
                )
            return
        changes = self.config_changes(cfg)
        if changes:
            raise ValueError(
                f"{self.root} holds a run with another configuration ("
                + "; ".join(changes[:8])
                + "). Use a new --run-dir, or the same options to resume."
            )
        want = config_digest(cfg)
        stamped = sorted(self.root.glob("checkpoints/*.json"))
        stamped += sorted(self.root.glob("methods/*/checkpoints/*.json"))
        for path in (self.buffer_path, *stamped):
            recorded = self.read_json(path).get("config_sha256") if path.exists() else None
            if recorded is not None and recorded != want:
                raise ValueError(
                    f"{path} was written under another configuration than {self.config_path} "
                    "(was config.json edited or replaced?): restore it, or use a new --run-dir"
                )

    def stage_outputs(self) -> list[str]:
        """Names of what the stages wrote here (config.json aside), for messages."""
        found = [n for n in _STAGE_FILES if (self.root / n).exists()]
        for name in _STAGE_DIRS:
            folder = self.root / name
            if folder.is_dir() and any(folder.iterdir()):
                found.append(f"{name}/")
        return found

    def check_writable(self) -> None:
        """Probe that every folder a stage writes to here takes a new file, and that
        metrics.jsonl takes appends: a read-only run directory is reported before the work
        (not after a whole evaluation)."""
        folders = [self.root] + [self.root / n for n in _STAGE_DIRS if (self.root / n).is_dir()]
        if self.datasets.is_dir():
            folders += sorted(p for p in self.datasets.iterdir() if p.is_dir())
        if self.stage_root != self.root and self.stage_root.is_dir():
            folders += [self.stage_root]
            folders += [p for p in sorted(self.stage_root.rglob("*")) if p.is_dir()]
        for folder in folders:
            try:
                fd, tmp = tempfile.mkstemp(dir=folder, prefix=".write-probe-")
                os.close(fd)
                os.unlink(tmp)
            except OSError as err:
                raise ValueError(
                    f"{folder} is not writable ({err.strerror or err}): the run directory "
                    "must be writable to resume or evaluate; fix its permissions or use "
                    "another --run-dir"
                ) from None
        if self.metrics_path.exists():
            try:
                open(self.metrics_path, "a").close()
            except OSError as err:
                raise ValueError(
                    f"{self.metrics_path} is not writable ({err.strerror or err}): fix its "
                    "permissions or use another --run-dir"
                ) from None

    @staticmethod
    def read_json(path: Path) -> dict[str, Any]:
        """A JSON object from `path`; ValueError naming the file when it is not one."""
        try:
            blob = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: not valid JSON ({err}); the file is damaged") from None
        if not isinstance(blob, dict):
            raise ValueError(f"{path}: expected a JSON object, found {type(blob).__name__}")
        return blob

    def load_config(self) -> RunConfig:
        if not self.config_path.exists():
            raise FileNotFoundError(
                f"{self.config_path} not found: run `cli.py build-buffer` (or `run`) first"
            )
        try:
            return RunConfig.from_dict(self.read_json(self.config_path))
        except (TypeError, ValueError) as err:
            msg = str(err)
            raise ValueError(
                msg if str(self.config_path) in msg else f"{self.config_path}: {msg}"
            ) from None

    def log(self, record: dict[str, Any]) -> None:
        """Append one metric line (namespaced keys), flushed at once."""
        self.root.mkdir(parents=True, exist_ok=True)
        stamp = {"time": round(time.time(), 3), "method": self.method}
        line = json.dumps({**stamp, **record}, default=float)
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
