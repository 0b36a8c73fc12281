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

`--pretrain-again` forks at pretraining instead (issue 14's leave-one-out rows that change
what pretraining reads: `agent.episodic`, `agent.entropy_form`, `agent.discount`, ...): any
`agent.*`, `pretrain.*` or `finetune.*` field may change, only the source's datasets and
buffer.json are taken (no checkpoint, no pretraining lines), and `cli.py run` with the
changed flags pretrains and finetunes on them. Stage A reads none of those sections (the
seed, `buffer.*` and `env.*` make the datasets; tests/test_bench_fork.py builds a
fresh run with such changes and gets the same fingerprints), so the fork is still the run
those flags make, without generating the datasets again.

    python bench/fork_finetune.py --pretrain-again runs/t5-s1 runs/noterm-s1 agent.episodic=false
    python cli.py run --seed 1 --agent.episodic false --run-dir runs/noterm-s1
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

AFTER_DATASETS = ("agent", "pretrain", "finetune")
"""The sections `--pretrain-again` may change: read by stages B and C, not by stage A."""


def parse_change(text: str, pretrain_again: bool = False) -> tuple[str, str, object]:
    """'section.field=JSON' -> (section, field, value); ValueError for a field the kept
    stages read (pretraining; with `pretrain_again`, the datasets) or a malformed change."""
    path, sep, raw = text.partition("=")
    section, _, name = path.partition(".")
    if not sep or not name:
        raise ValueError(f"{text!r}: expected section.field=JSON_VALUE")
    if pretrain_again:
        if section not in AFTER_DATASETS:
            allowed = ", ".join(s + ".*" for s in AFTER_DATASETS)
            raise ValueError(f"{text!r}: the datasets depend on {section}; {allowed} may change")
    elif section not in ("agent", "finetune") or read_by_pretraining(section, name):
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


def fork(src: Path, dst: Path, changes: list[str], pretrain_again: bool = False) -> RunConfig:
    if dst.exists():
        raise FileExistsError(f"{dst} exists: choose a new run directory")
    if not (src / "buffer.json").exists():
        raise FileNotFoundError(f"{src} has no buffer.json: its datasets are not built")
    if not pretrain_again and not (src / "checkpoints" / "pretrained.json").exists():
        raise FileNotFoundError(f"{src} has no pretrained checkpoint")
    blob = json.loads((src / "config.json").read_text())
    parsed = [parse_change(c, pretrain_again) for c in changes]
    sections = {f.name: f.default_factory for f in dataclasses.fields(RunConfig)}
    fields = {n: {f.name: f for f in dataclasses.fields(sections[n])} for n in AFTER_DATASETS}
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
    lines = (src / "metrics.jsonl").read_text().splitlines(keepends=True)
    if pretrain_again:  # the datasets' lines only: pretraining and finetuning are this run's
        (dst / "metrics.jsonl").write_text("".join(x for x in lines if '"build-buffer"' in x))
        return cfg
    meta = with_planning_fields(checkpoint.load_meta(src / "checkpoints" / "pretrained"), cfg)
    meta.update(config_sha256=want, buffer_sha256=buffer_digest(RunDir(dst)), forked_from=str(src))
    checkpoint.copy(src / "checkpoints" / "pretrained", dst / "checkpoints" / "pretrained", meta)
    (dst / "metrics.jsonl").write_text("".join(x for x in lines if '"stage": "finetune"' not in x))
    return cfg


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("changes", nargs="+", help="section.field=JSON_VALUE")
    p.add_argument("--pretrain-again", action="store_true",
                   help="fork at pretraining: take only the datasets; agent.* and pretrain.* "
                        "may change too")  # fmt: skip
    args = p.parse_args()
    fork(args.src, args.dst, args.changes, args.pretrain_again)
    at = "pretraining" if args.pretrain_again else "finetuning"
    print(f"forked {args.src} -> {args.dst} at {at}: {' '.join(args.changes)}")


if __name__ == "__main__":
    main()
