"""Reference rows for the report: the same held-out task driven by a uniformly random policy
and by the classical reference driver, so the learned agent's Appendix E row has a floor and
a ceiling beside it (the paper compares against IQL, SAC and FOWM; those come later)."""

from __future__ import annotations

import json

import numpy as np

from pia.pipeline.config import RunConfig
from pia.pipeline.finetune import episode_seed, make_env
from pia.pipeline.rundir import RunDir, write_json_atomic


def _episode(env, policy, seed: int) -> dict:
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy(env, rng))
    return {k: v for k, v in info.items() if isinstance(v, int | float | str | list)}


def _random(env, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, 3).astype(np.float32)


def _driver(env, rng: np.random.Generator) -> np.ndarray:
    from pia.env.driver import ReferenceDriver

    core = env.core
    if getattr(env, "_pia_driver", None) is None:
        env._pia_driver = ReferenceDriver(core.track)
    return env._pia_driver.act(core)[0].astype(np.float32)


MAX_BASELINE_EPISODES = 10
"""Baseline episodes per row: those of the first min(finetune.episodes, 10) finetuning
episodes' seeds (the agent's starts); more would cost the paper preset hours."""


def baseline_summaries(run: RunDir, cfg: RunConfig) -> dict[str, list]:
    """{'random policy': [...], 'reference driver': [...]} episode summaries on the finetuning
    task from the seeds (starts) of the first finetuning episodes, computed once and cached
    in RUN/baselines.json."""
    path = run.root / "baselines.json"
    if path.exists():
        return json.loads(path.read_text())
    n = min(cfg.finetune.episodes, MAX_BASELINE_EPISODES)
    seeds = [episode_seed(cfg, k) for k in range(n)]
    out = {}
    for name, policy in (("random policy", _random), ("reference driver", _driver)):
        env = make_env(cfg)
        try:
            out[name] = [_episode(env, policy, seed=s) for s in seeds]
        finally:
            env.close()
    write_json_atomic(path, out)
    return out
