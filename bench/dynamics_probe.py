"""Evidence tool (issue 14): the probe metrics of a run's TD-MPC2 checkpoints, including the
latent model's one-step error against "nothing moves" (`probe/*_dyn_r2`, pia.tdmpc2.probe),
for runs made before pretraining logged them.

    python bench/dynamics_probe.py runs/def-s0 runs/def-s1 runs/def-s2 [--checkpoint pretrained]

Prints one line per run: data_dyn_r2 (B_offline's transitions), task_dyn_r2 (those on the
finetuning track, e.g. its ODE data), and the Q probes at rest; `--json FILE` writes them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pia.pipeline.buffer import offline_sources, open_offline
from pia.pipeline.methods import agent_adapter
from pia.pipeline.pretrain import load_agent, offline_sampler
from pia.pipeline.probes import build_probes, probe_log
from pia.pipeline.rundir import RunDir

KEYS = ("probe/data_dyn_r2", "probe/task_dyn_r2", "probe/data_dyn_mse", "probe/task_dyn_mse",
        "probe/rest_straight_margin", "probe/rest_q_spread")  # fmt: skip


def run_probes(run_dir: Path, checkpoint: str) -> dict:
    run = RunDir(run_dir)
    cfg = run.load_config()
    planner = agent_adapter(cfg)
    if not planner.probes:
        raise ValueError(f"{run_dir}: method {cfg.method!r} has no TD-MPC2 probes")
    sampler = offline_sampler(open_offline(run, cfg.seed, offline_sources(cfg)), cfg, planner)
    state, tcfg, _ = load_agent(run.checkpoints / checkpoint, run, cfg, keys=())
    return probe_log(state, tcfg, build_probes(cfg, sampler))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--checkpoint", default="pretrained", help="pretrained or finetune-latest")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    out = {}
    for r in args.runs:
        m = run_probes(r, args.checkpoint)
        out[str(r)] = m
        print(f"{r} ({args.checkpoint}): " + "  ".join(
            f"{k.removeprefix('probe/')} {m[k]:.3g}" for k in KEYS if k in m))  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
