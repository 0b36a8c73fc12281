"""Adopting another run directory's pretrained checkpoint (`--reuse-pretrained DIR`).

Stage B reads the method, the seed, the agent, pretraining and baseline sections of the
config, B_offline (buffer.json's entries, with content fingerprints) and the track
vocabulary (the one-hot slots); it does not read `finetune.*`, except that the finetuning
track is one of the slots. So PIA-MBRL-ODE pretrained for the oval and for redwood is one
computation when both are slots already (the paper pretrains once, then finetunes on each
held-out track, Sec. 4.2). Where DIR's pretraining inputs equal this run's, its final
checkpoint is taken instead of pretraining again: a cache, never a change of result (the
checkpoint is what this run's own stage B would write, bit-identical on the same machine).
Anything else (DIR missing, not pretrained yet, other inputs, this run already pretraining)
leaves stage B to run as usual, with a note saying why.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from pia import checkpoint
from pia.pipeline.buffer import read_buffer, track_vocab
from pia.pipeline.config import RunConfig
from pia.pipeline.rundir import RunDir, _diff, config_digest, write_json_atomic

PLANNING_ONLY = (
    "prior_mean", "max_std", "min_std", "temperature", "num_samples", "iterations",
    "num_elites", "num_pi_trajs", "uncertainty", "uncertainty_coef",
)  # fmt: skip
"""The RunConfig.agent fields only pia.tdmpc2.planner reads (MPPI and its uncertainty
penalty, Sec. 3.4): the 'W/o uncertainty' ablation (Table 10) pretrains as PIA-MBRL-ODE."""

NOT_READ_BY_PRETRAINING: dict[str, tuple[str, ...] | None] = {
    "name": None,
    "finetune": None,
    "agent": PLANNING_ONLY,
}
"""What of a RunConfig stage B does not read: whole sections (None) or the fields named.
The finetuning track enters as a slot; the agent's planning-only fields shape MPPI's search
at finetuning, never an update, so the pretrained weights do not depend on them (they do go
into the checkpoint's agent config, which finetuning plans with: `with_planning_fields`;
tests/test_pipeline_reuse.py pretrains with all of them changed and gets the same arrays).
The one definition `--reuse-pretrained`, the experiment plan and bench/fork_finetune.py use."""


def read_by_pretraining(section: str, name: str) -> bool:
    """Whether stage B reads RunConfig field `section.name`."""
    if section not in NOT_READ_BY_PRETRAINING:
        return True
    fields = NOT_READ_BY_PRETRAINING[section]
    return fields is not None and name not in fields


def pretraining_view(cfg: RunConfig) -> dict:
    """`cfg.to_dict()` without what stage B does not read."""
    out = {}
    for section, value in cfg.to_dict().items():
        if section in NOT_READ_BY_PRETRAINING and NOT_READ_BY_PRETRAINING[section] is None:
            continue
        if isinstance(value, dict):
            value = {k: v for k, v in value.items() if read_by_pretraining(section, k)}
        out[section] = value
    return out


def with_planning_fields(meta: dict, cfg: RunConfig) -> dict:
    """Checkpoint metadata `meta` with its agent config's planning-only fields set to this
    run's (those the method's agent config has: FOWM's has no `prior_mean`)."""
    from pia.pipeline.pretrain import agent_config

    mine = agent_config(cfg).to_dict()
    agent = dict(meta["config"])
    for name in NOT_READ_BY_PRETRAINING["agent"] or ():
        if name in agent and name in mine:
            agent[name] = mine[name]
    return {**meta, "config": agent}


def pretraining_inputs(run: RunDir, cfg: RunConfig) -> dict:
    """Everything stage B of `cfg.method` reads, as one comparable JSON object."""
    blob = pretraining_view(cfg)
    entries = []
    for e in read_buffer(run):
        e = dict(e)
        if e.get("external"):
            e["path"] = str(Path(e["path"]).resolve())
        entries.append(e)
    return {"config": blob, "track_vocab": track_vocab(cfg), "datasets": entries}


def adopt_pretrained(run: RunDir, cfg: RunConfig, source: Path, log=print) -> bool:
    """Copy SOURCE's final stage B checkpoint of `cfg.method` into `run` when the
    pretraining inputs are equal; True if adopted. `run` is the method's RunDir
    (`RunDir.for_method`), `source` the other run's root directory."""
    final = run.checkpoints / "pretrained"
    if final.with_suffix(".json").exists():
        return False  # done here already
    src_root = Path(source)
    why = _refusal(run, cfg, src_root)
    if why:
        log(f"--reuse-pretrained {src_root}: {why}; pretraining here")
        return False
    src = RunDir(src_root, cfg.method)
    meta = with_planning_fields(checkpoint.load_meta(src.checkpoints / "pretrained"), cfg)
    meta.update(config_sha256=config_digest(cfg), reused_from=str(src_root.resolve()))
    if (src.stage_root / "agent.json").exists():
        run.stage_root.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run.stage_root / "agent.json", meta["config"])
    _copy_pretrain_lines(src, run, str(src_root.resolve()))
    checkpoint.copy(src.checkpoints / "pretrained", final, meta)  # the sidecar last: done
    log(f"pretrained checkpoint of {cfg.method} taken from {src_root} (same pretraining inputs)")
    return True


def _refusal(run: RunDir, cfg: RunConfig, src_root: Path) -> str:
    """Why SOURCE's checkpoint cannot stand for this run's stage B ('' if it can)."""
    from pia.pipeline.pretrain import RESUME_KEYS, check_provenance

    if not src_root.is_dir():
        return "not a directory (yet)"
    if (run.checkpoints / "pretrain-latest.json").exists():
        return "this run has begun pretraining itself (pretrain-latest exists)"
    try:
        src_cfg = dataclasses.replace(RunDir(src_root).load_config(), method=cfg.method)
        src = RunDir(src_root, cfg.method)
        path = src.checkpoints / "pretrained"
        if not path.with_suffix(".json").exists():
            return f"no finished pretraining of {cfg.method} there (no {path}.json)"
        mine, theirs = pretraining_inputs(run, cfg), pretraining_inputs(src, src_cfg)
        meta = checkpoint.load_meta(path)
        check_provenance(path, meta, src, src_cfg, RESUME_KEYS)
    except (OSError, ValueError, TypeError, KeyError) as err:
        return f"unreadable ({err})"
    if mine != theirs:
        diff = _diff(theirs, mine)
        shown = "; ".join(diff[:3]) + (f"; ... ({len(diff)} in all)" if len(diff) > 3 else "")
        return f"other pretraining inputs ({shown})"
    return ""


def _copy_pretrain_lines(src: RunDir, run: RunDir, origin: str) -> None:
    """SOURCE's stage B metric lines of this method, marked with their origin; the probes
    of the standing start and of the finetuning track's transitions (`probe/rest*`,
    `probe/task*`) are of SOURCE's finetuning track, so they go."""
    if not src.metrics_path.exists():
        return
    out = []
    for line in src.metrics_path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a torn last line of a crashed writer
        if rec.get("stage") != "pretrain" or rec.get("method") != run.method:
            continue
        rec = {k: v for k, v in rec.items() if not k.startswith(("probe/rest", "probe/task"))}
        out.append(json.dumps({**rec, "reused_from": origin}))
    run.root.mkdir(parents=True, exist_ok=True)
    with open(run.metrics_path, "a") as f:
        f.write("".join(x + "\n" for x in out))
