"""Stage C of Algorithm 1: online finetuning in the target simulator, train-after-collect.

The agent is the method's planner (pia.pipeline.methods.planner_agent: TD-MPC2 for PIA-MBRL,
FOWM for the FOWM baseline); the loop below is the same for both.

Per episode: drive with the planner (no updates while the episode runs, Section 3.4), commit
the episode to B_online, then do `updates_per_step * episode_length` updates on batches
mixed 50/50 from B_offline and B_online (Algorithm 1 lines 13-24), then checkpoint.

The green surface's grip belongs to the session: it carries from episode to episode, and
each summary records the session's crossings, from which a resumed run restores it.

Crash consistency: the episode summary (RUN/episodes/finetune-K.json) is written before the
episode is committed to B_online, and the checkpoint records how many episodes its updates
include. A rerun after a crash re-collects an episode that was not committed, or does the
updates of one that was, and never counts an episode twice.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from pia.env.actions import ACTION_SEMANTICS
from pia.pipeline.buffer import SOURCES, offline_sources, open_offline, track_vocab
from pia.pipeline.config import RunConfig
from pia.pipeline.pretrain import (
    ACT_DIM,
    OBS_DIM,
    load_agent,
    namespaced,
    provenance,
    rng_from_state,
    rng_state,
    sequence_sampler,
)
from pia.pipeline.probes import build_probes, probe_log
from pia.pipeline.rundir import RunDir, write_json_atomic
from pia.progress import Progress


def source_name(cfg: RunConfig) -> str:
    """Source id of the online episodes: 'target' for the target simulator (Assetto Corsa's
    role), 'ode' when finetuning runs in an ODE environment (e.g. the ODE-only checks)."""
    return "target" if cfg.finetune.dynamics == "target" else "ode"


def make_env(cfg: RunConfig):
    from pia.env.racing import RacingEnv

    return RacingEnv(track=cfg.finetune.track, dynamics=cfg.finetune.dynamics,
                     config=cfg.finetune_env())  # fmt: skip


def task_ids(cfg: RunConfig) -> tuple[int, int]:
    """(track id, source id) of the finetuning task in the agent's task vector; ValueError
    when finetune.track is not one of the run's tracks."""
    vocab = track_vocab(cfg)
    if cfg.finetune.track not in vocab:
        raise ValueError(
            f"finetune.track {cfg.finetune.track!r} is not in the experiment's tracks {vocab}"
        )
    return vocab.index(cfg.finetune.track), SOURCES.index(source_name(cfg))


def episode_seed(cfg: RunConfig, k: int) -> int:
    """Seed of finetuning episode k (its start, for rolling starts): the report's baseline
    rows drive from the same seeds."""
    return cfg.seed * 100_003 + k


def run_episode(
    env, state, tcfg, track_id: int, source_id: int, seed: int, explore: bool, bar=None,
    agent=None, actor: str = "planner",
):  # fmt: skip
    """Drive one episode with `agent` (an agent module with pia.tdmpc2's `act`,
    `act_policy` and `initial_mean`; default pia.tdmpc2): its MPPI planner, or with
    `actor='prior'` its policy prior alone (FinetuneConfig.actor). Returns (state,
    transitions, summary)."""
    if agent is None:
        from pia.tdmpc2 import agent
    if actor not in ("planner", "prior"):
        raise ValueError(f"actor={actor!r}: choose 'planner' or 'prior'")

    obs, info = env.reset(seed=seed)
    mean = agent.initial_mean(tcfg, 1, ACT_DIM)
    first = np.ones(1, bool)
    observations, actions, rewards = [obs], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        if actor == "prior":
            state, out_action = agent.act_policy(
                state, tcfg, obs[None], [track_id], [source_id], explore=explore
            )
        else:
            state, out = agent.act(
                state, tcfg, obs[None], [track_id], [source_id], mean, first, explore=explore
            )
            mean, first, out_action = np.asarray(out.mean), np.zeros(1, bool), out.action
        action = np.asarray(out_action, np.float32)[0]
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        if bar is not None:
            bar.update(1)
    summary = episode_summary(env, info, terminated, truncated)
    transitions = (
        np.asarray(observations, np.float32),
        np.asarray(actions, np.float32),
        np.asarray(rewards, np.float32),
        bool(terminated),
        bool(truncated),
    )
    return state, transitions, summary


def episode_summary(env, info: dict, terminated: bool, truncated: bool) -> dict:
    """The JSON summary of an episode that just ended in `env` (a RacingEnv): the scalar and
    list entries of its last info (reason, laps, lap times, distance, return), its flags and
    where the car stopped (Fig. 3a)."""
    tel = env.core.state.tel
    return {
        **{k: v for k, v in info.items() if isinstance(v, int | float | str | list)},
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "end_x_m": float(tel.x_m[0]) if tel is not None else math.nan,
        "end_y_m": float(tel.y_m[0]) if tel is not None else math.nan,
    }


def _online_writer(run: RunDir, cfg: RunConfig, dynamics_digest: str, agent_name: str):
    from pia.env.observation import LAYOUT_NAME
    from pia.store import DatasetMeta, DatasetWriter

    f = cfg.finetune
    meta = DatasetMeta(
        obs_layout=LAYOUT_NAME,
        obs_dim=OBS_DIM,
        act_dim=ACT_DIM,
        action_semantics=ACTION_SEMANTICS,
        track_id=f.track,
        source_id=source_name(cfg),
        surface=f.surface,
        dynamics=f.dynamics,
        dynamics_digest=dynamics_digest,
        policy=f"{agent_name}-finetune",
        seed=cfg.seed,
    )
    return DatasetWriter(run.online(f.track), meta)


def _episode_path(run: RunDir, k: int) -> Path:
    return run.episodes / f"finetune-{k:04d}.json"


def finetune(run: RunDir, cfg: RunConfig) -> dict:
    """Online episodes with train-after-collect and 50/50 batches (Algorithm 1 part C), for
    the method's planning agent; a method without offline data (TD-MPC2 scratch) learns
    from online batches alone."""
    from pia.pipeline.methods import needs_buffer, planner_agent
    from pia.store import BalancedSampler, Dataset

    planner = planner_agent(cfg)
    agent = planner.module

    f = cfg.finetune
    latest = run.checkpoints / "finetune-latest"
    source = latest if latest.with_suffix(".json").exists() else run.checkpoints / "pretrained"
    if not source.with_suffix(".json").exists():
        raise FileNotFoundError(
            f"no pretrained checkpoint in {run.checkpoints}: run `cli.py pretrain` first"
        )
    state, tcfg, meta = load_agent(source, run, cfg)
    update_cfg = finetune_update_config(tcfg, f.lr_scale)
    episodes_done = int(meta.get("episodes_done", 0))
    rng = (
        rng_from_state(meta.get("sampler_rng"), f"checkpoint {source}")
        if "episodes_done" in meta
        else np.random.default_rng(cfg.seed + 2)
    )
    record = provenance(run, cfg)
    track_id, source_id = task_ids(cfg)
    offline = None
    if needs_buffer(cfg.method):
        datasets = open_offline(run, cfg.seed, offline_sources(cfg))
        offline = sequence_sampler(datasets, cfg, tcfg.horizon)
    probes = build_probes(cfg, offline) if planner.probes else {}
    env = make_env(cfg)
    writer = _online_writer(run, cfg, env.core.dynamics.params_digest(), planner.name)
    online_path = run.online(f.track)
    _check_online(online_path, episodes_done, source)
    t0 = time.perf_counter()
    try:
        with Progress(f.episodes, f"finetune {cfg.method}", initial=episodes_done) as bar:
            for k in range(episodes_done, f.episodes):
                committed = (
                    Dataset.open(online_path).num_episodes
                    if (online_path / "manifest.json").exists()
                    else 0
                )
                if committed <= k:  # collect episode k (again, if a crash lost it)
                    env.core.restore_session(session_laps(run, k, f.surface))
                    state, trans, summary = run_episode(
                        env,
                        state,
                        tcfg,
                        track_id,
                        source_id,
                        seed=episode_seed(cfg, k),
                        explore=True,
                        agent=agent,
                        actor=f.actor,
                    )
                    summary = {"episode": k, **summary}
                    write_json_atomic(_episode_path(run, k), summary)
                    writer.add_episode(*trans)
                    run.log({"stage": "finetune", "episode": k, **_episode_metrics(summary)})
                online_ds = Dataset.open(online_path)
                n_steps = online_ds.episode(k)["action"].shape[0]
                online = sequence_sampler([online_ds], cfg, tcfg.horizon)
                share = online_share(f.online_fraction, f.online_ramp_steps,
                                     online_ds.num_transitions)  # fmt: skip
                mixed = (
                    online
                    if offline is None
                    else BalancedSampler(offline, online, fraction=1.0 - share)
                )
                info = {}
                for _ in range(math.ceil(n_steps * f.updates_per_step)):
                    batch = mixed.sample(rng, tcfg.batch_size)
                    state, info = agent.update(state, update_cfg, batch)
                if info:
                    run.log(
                        {
                            "stage": "finetune",
                            "episode": k,
                            "finetune/online_share": share,
                            **namespaced("train", {a: float(b) for a, b in info.items()}),
                            **probe_log(state, tcfg, probes),
                        }
                    )
                extra = {"sampler_rng": rng_state(rng), "episodes_done": k + 1, **record}
                agent.save(latest, state, tcfg, extra)
                summary = run.read_json(_episode_path(run, k))
                bar.update(1, reason=summary.get("reason", "?"), laps=summary.get("lap_count", 0))
    finally:
        writer.close()
        env.close()
    return {"episodes": f.episodes, "wall_s": time.perf_counter() - t0}


def online_share(online_fraction: float, ramp_steps: int, online_transitions: int) -> float:
    """Share of a finetuning batch drawn from B_online (FinetuneConfig.online_ramp_steps):
    `online_fraction` (Algorithm 1) without a ramp, else online_fraction * n / (n + R) for
    n online transitions, so a buffer of one short episode does not make half of every
    batch. Positive whenever B_online holds a transition (the sampler takes at least one)."""
    if ramp_steps == 0:
        return online_fraction
    n = max(int(online_transitions), 1)
    return online_fraction * n / (n + ramp_steps)


def finetune_update_config(agent_cfg, lr_scale: float):
    """The agent config of the finetuning updates: the learning rates (`lr`, and `enc_lr`
    where the agent has one) times `finetune.lr_scale`; the config itself for 1, so the
    default run updates exactly as before. Adam's state does not hold the rate, so the
    pretrained optimiser state goes on unchanged."""
    if lr_scale == 1.0:
        return agent_cfg
    names = [n for n in ("lr", "enc_lr") if hasattr(agent_cfg, n)]
    return dataclasses.replace(agent_cfg, **{n: getattr(agent_cfg, n) * lr_scale for n in names})


def session_laps(run: RunDir, k: int, surface: str) -> int:
    """Start-line crossings of the finetuning session before episode k: the green surface's
    grip state, which carries across the run's episodes as Assetto Corsa's dynamic track
    does across a session (reference/env.md, Surfaces). Saved in each episode's summary
    (`session_laps`, after the episode), so a resumed run continues with the grip it had.
    Summaries written before this state existed have none: 0 unless the surface is green,
    whose grip it sets (then the summary is refused)."""
    if k == 0:
        return 0
    path = _episode_path(run, k - 1)
    summary = run.read_json(path)
    laps = summary.get("session_laps")
    if laps is None and surface != "green":
        return 0
    if isinstance(laps, bool) or not isinstance(laps, int) or laps < 0:
        raise ValueError(
            f"{path}: 'session_laps' must be an integer >= 0, got {laps!r}; the summary is "
            "damaged or older than the session grip state: restore it, or use a new --run-dir"
        )
    return laps


def _check_online(path: Path, episodes_done: int, source: Path) -> None:
    """B_online holds the episodes the checkpoint's updates include, and at most one more
    (committed before a crash cut its updates); anything else was not written by this run."""
    from pia.store.schema import read_manifest

    committed = read_manifest(path)[1].episodes if (path / "manifest.json").exists() else 0
    if committed not in (episodes_done, episodes_done + 1):
        raise ValueError(
            f"B_online {path} holds {committed} committed episodes, but checkpoint {source} "
            f"includes the updates of {episodes_done}: the dataset was changed outside this "
            "run; restore it, or use a new --run-dir"
        )


def _episode_metrics(summary: dict) -> dict:
    keys = ("reason", "lap_count", "best_lap_s", "distance_m", "episode_return", "episode_steps")
    return {f"episode/{k}": summary[k] for k in keys if k in summary}


def finetune_summaries(run: RunDir) -> list[dict]:
    """The per-episode summaries of the finetuning stage, in episode order; ValueError naming
    a damaged file."""
    return [run.read_json(p) for p in sorted(run.episodes.glob("finetune-*.json"))]
