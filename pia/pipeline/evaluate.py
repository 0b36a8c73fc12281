"""`cli.py eval`: drive a checkpoint's planner without exploration noise and report the
Appendix E metrics of those episodes."""

from __future__ import annotations

from pathlib import Path

from pia.pipeline.config import RunConfig
from pia.pipeline.finetune import make_env, run_episode, task_ids
from pia.pipeline.pretrain import load_agent
from pia.pipeline.rundir import RunDir, write_json_atomic
from pia.progress import Progress


def latest_checkpoint(run: RunDir) -> Path:
    for name in ("finetune-latest", "pretrained", "pretrain-latest"):
        path = run.checkpoints / name
        if path.with_suffix(".json").exists():
            return path
    raise FileNotFoundError(f"no checkpoint in {run.checkpoints}: run pretrain or finetune first")


def evaluate(run: RunDir, cfg: RunConfig, checkpoint: Path | None = None) -> dict:
    """Drive `checkpoint` (default: the run's latest) on the finetuning task; a checkpoint of
    another experiment is accepted if its track one-hot slots match this run's."""
    from pia.env.metrics import episode_metrics
    from pia.pipeline.methods import planner_agent

    module = planner_agent(cfg).module
    path = checkpoint or latest_checkpoint(run)
    state, tcfg, _ = load_agent(path, run, cfg, keys=("track_vocab",))
    f = cfg.finetune
    track_id, source_id = task_ids(cfg)
    env = make_env(cfg)
    summaries = []
    try:
        with Progress(f.eval_episodes * f.max_episode_steps, "eval") as bar:
            for k in range(f.eval_episodes):
                state, _, summary = run_episode(
                    env,
                    state,
                    tcfg,
                    track_id,
                    source_id,
                    seed=10_000_019 + k,
                    explore=False,
                    bar=bar,
                    agent=module,
                    actor=f.actor,
                )
                summaries.append({"episode": k, **summary})
    finally:
        env.close()
    result = {
        "checkpoint": str(path),
        "metrics": episode_metrics(summaries),
        "episodes": summaries,
    }
    write_json_atomic(run.stage_root / "eval.json", result)
    return result
