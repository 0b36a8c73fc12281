"""Stage C of `--method iql`: no finetuning, evaluation episodes of the offline policy.

The paper evaluates IQL offline ("All evaluations are conducted in the offline setting",
App. G.2): its Table 7 row reports the best lap and reward of the pretrained policy on the
held-out task. Here that policy (the deterministic mean action tanh(mu(s)), pia.iql.agent.act)
drives `finetune.episodes` episodes from the finetuning episodes' starts (`episode_seed`),
with the same episode cap, in the target simulator. Stage B is the shared offline stage
(pia.pipeline.pretrain, 1-step transition batches of the target-simulator datasets).

Resumable per episode: RUN/methods/iql/episodes/eval-K.json is written when episode K ends;
a rerun drives only the missing ones (the policy is deterministic, so a re-driven episode is
the one that was lost).
"""

from __future__ import annotations

import time

import numpy as np

from pia.pipeline.config import RunConfig
from pia.pipeline.finetune import episode_seed, episode_summary, make_env
from pia.pipeline.rundir import RunDir, write_json_atomic
from pia.progress import Progress


def policy_episode(env, policy, seed: int) -> dict:
    """Drive `policy(obs (125,)) -> action (3,)` for one episode from `seed`'s start; the
    episode's summary (pia.pipeline.finetune.episode_summary)."""
    obs, info = env.reset(seed=seed)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy(obs))
    return episode_summary(env, info, terminated, truncated)


def evaluate_offline(run: RunDir, cfg: RunConfig) -> dict:
    """Record that IQL skips finetuning, then drive the pretrained policy for the episodes
    of its row (RUN/methods/iql/episodes/eval-K.json)."""
    from pia.iql import agent
    from pia.pipeline.methods import IQL_NO_FINETUNING
    from pia.pipeline.pretrain import load_agent

    final = run.checkpoints / "pretrained"
    if not final.with_suffix(".json").exists():
        raise FileNotFoundError(
            f"no pretrained IQL checkpoint in {run.checkpoints}: run `cli.py pretrain "
            f"--method iql --run-dir {run.root}` first"
        )
    note = run.stage_root / "finetune.json"
    if not note.exists():
        write_json_atomic(note, {"finetuning": False, "reason": IQL_NO_FINETUNING})
        run.log({"stage": "finetune", "skipped": IQL_NO_FINETUNING})
    state, icfg, _ = load_agent(final, run, cfg)
    f = cfg.finetune

    def policy(obs: np.ndarray) -> np.ndarray:
        _, action = agent.act(state, icfg, obs[None], deterministic=True)
        return np.asarray(action, np.float32)[0]

    env = make_env(cfg)
    t0 = time.perf_counter()
    todo = [k for k in range(f.episodes) if not _eval_path(run, k).exists()]
    try:
        with Progress(f.episodes, "evaluate iql", initial=f.episodes - len(todo)) as bar:
            for k in todo:
                summary = {"episode": k, **policy_episode(env, policy, episode_seed(cfg, k))}
                write_json_atomic(_eval_path(run, k), summary)
                run.log({"stage": "evaluate", "episode": k, **_metrics(summary)})
                bar.update(1, reason=summary.get("reason", "?"))
    finally:
        env.close()
    return {"episodes": f.episodes, "finetuning": False, "wall_s": time.perf_counter() - t0}


def _eval_path(run: RunDir, k: int):
    return run.episodes / f"eval-{k:04d}.json"


def _metrics(summary: dict) -> dict:
    keys = ("reason", "lap_count", "best_lap_s", "distance_m", "episode_return", "episode_steps")
    return {f"episode/{k}": summary[k] for k in keys if k in summary}
