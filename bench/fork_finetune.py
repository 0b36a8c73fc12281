"""Evidence tool: finetune one pretrained checkpoint under other finetuning or planning
options, without pretraining again (issue 14's variants p1, n1, u0, nb).

Copies RUN_SRC's config.json (with the changes), buffer.json and checkpoints/pretrained.*
into a new run directory RUN_DST (the source's generated datasets are symbolic links there;
its online data is not taken), with the configuration digest that the run's checks
compare rewritten to the new configuration's, and the pretraining lines of metrics.jsonl.
Only fields that pretraining does not read may change: `finetune.*` and the planning-only
agent fields (pia.pipeline.reuse.PLANNING_ONLY: `agent.prior_mean`, `agent.max_std`,
`agent.temperature`, ...; also written into the checkpoint's agent config, which finetuning
plans with). Anything else is refused, so the fork is the
run that `cli.py run` with the changed flags would make, pretraining included.

    python bench/fork_finetune.py runs/x1-s1 runs/n1-s1 agent.prior_mean=true agent.max_std=0.1
    python cli.py run <the flags of runs/x1-s1> --agent.prior_mean true --agent.max_std 0.1 \\
        --run-dir runs/n1-s1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from pia import checkpoint
from pia.pipeline.buffer import buffer_digest
from pia.pipeline.checks import optional_kind
from pia.pipeline.config import RunConfig
from pia.pipeline.reuse import NOT_READ_BY_PRETRAINING, read_by_pretraining, with_planning_fields
from pia.pipeline.rundir import RunDir, config_digest, write_json_atomic


def parse_change(text: str) -> tuple[str, str, object]:
    """'section.field=JSON' -> (section, field, value); ValueError for a field pretraining
    reads or a malformed change."""
    path, sep, raw = text.partition("=")
    section, _, name = path.partition(".")
    if not sep or not name:
        raise ValueError(f"{text!r}: expected section.field=JSON_VALUE")
    if section not in ("agent", "finetune") or read_by_pretraining(section, name):
        planning = ", ".join(NOT_READ_BY_PRETRAINING["agent"] or ())
        raise ValueError(f"{text!r}: pretraining reads {path}; only finetune.* and "
                         f"agent.{{{planning}}} may change")  # fmt: skip
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # a bare string such as prior
    return section, name, value


def _is_float_field(field: dataclasses.Field) -> bool:
    """A field typed float (or float | None): a JSON integer given for it must become a
    float, or config.json would record 5 where the command line's 5.0 digests otherwise."""
    return optional_kind(str(field.type))[0] == "float"  # as the CLI's flags read it


def fork(src: Path, dst: Path, changes: list[str]) -> RunConfig:
    if dst.exists():
        raise FileExistsError(f"{dst} exists: choose a new run directory")
    if not (src / "checkpoints" / "pretrained.json").exists():
        raise FileNotFoundError(f"{src} has no pretrained checkpoint")
    blob = json.loads((src / "config.json").read_text())
    parsed = [parse_change(c) for c in changes]
    sections = {f.name: f.default_factory for f in dataclasses.fields(RunConfig)}
    fields = {
        n: {f.name: f for f in dataclasses.fields(sections[n])} for n in ("agent", "finetune")
    }
    for section, name, value in parsed:
        if name not in fields[section]:
            raise ValueError(f"{section}.{name}: no such field")
        if isinstance(value, int) and not isinstance(value, bool):
            value = float(value) if _is_float_field(fields[section][name]) else value
        blob[section][name] = value  # (an older config.json may lack a newer field)
    cfg = RunConfig.from_dict(blob)  # validated
    (dst / "checkpoints").mkdir(parents=True)
    write_json_atomic(dst / "config.json", cfg.experiment_dict())
    want = config_digest(cfg)
    buffer = json.loads((src / "buffer.json").read_text())
    for entry in buffer["datasets"]:  # the source's own datasets: linked, never copied
        if not entry.get("external"):
            link = dst / entry["path"]
            link.parent.mkdir(parents=True, exist_ok=True)
            link.symlink_to((src / entry["path"]).resolve(), target_is_directory=True)
    write_json_atomic(dst / "buffer.json", {**buffer, "config_sha256": want})
    meta = with_planning_fields(checkpoint.load_meta(src / "checkpoints" / "pretrained"), cfg)
    meta.update(config_sha256=want, buffer_sha256=buffer_digest(RunDir(dst)), forked_from=str(src))
    checkpoint.copy(src / "checkpoints" / "pretrained", dst / "checkpoints" / "pretrained", meta)
    lines = (src / "metrics.jsonl").read_text().splitlines(keepends=True)
    (dst / "metrics.jsonl").write_text("".join(x for x in lines if '"stage": "finetune"' not in x))
    return cfg


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("changes", nargs="+", help="section.field=JSON_VALUE")
    args = p.parse_args()
    fork(args.src, args.dst, args.changes)
    print(f"forked {args.src} -> {args.dst}: {' '.join(args.changes)}")


if __name__ == "__main__":
    main()
