"""Online SAC over a gymnasium vector env (discor.pytorch `agent.py` loop, batched over N envs).

Per vector step: uniform random actions while fewer than `start_steps` transitions were
collected, else a ~ pi(.|s); the N transitions go through the n-step assembler into the
replay buffer (and, when given, to an episode recorder writing a dataset); then
`utd_ratio * N` gradient updates are due, run in jitted chunks of `updates_per_call`.
Time-limit truncation bootstraps, termination does not. Both gymnasium autoreset modes
(next-step, same-step) are handled; the env's mode is read from its metadata.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np

from pia import checkpoint
from pia.collect import EpisodeRecorder, VectorStepper, racing_episode_params, racing_meta
from pia.progress import Progress
from pia.sac import agent
from pia.sac.config import SACConfig
from pia.sac.nstep import NStepAssembler
from pia.sac.replay import ReplayBuffer


@dataclass(frozen=True)
class TrainConfig:
    """The online loop around the SAC update (budgets, ratios, logging, checkpoints)."""

    total_env_steps: int = 100_000
    """Transitions to collect, summed over the N envs."""
    utd_ratio: float = 1.0
    """Gradient updates per collected transition (paper F.8: UTD = 1)."""
    updates_per_call: int = 1
    """K updates per jitted call (lax.scan over K pre-sampled batches); K > 1 is faster and
    lets updates lag the data by fewer than K steps."""
    seed: int = 0
    """Seeds the agent's PRNG key, the replay sampler, random start actions and env resets."""
    eval_interval: int = 0
    """Env steps between deterministic evaluations (0: none; Table 15 uses 100,000)."""
    eval_episodes: int = 1
    """Episodes per evaluation, spread over the eval env's copies (Table 15: 1)."""
    log_interval: int = 1000
    """Env steps between rows of training metrics."""
    checkpoint_interval: int = 0
    """Env steps between checkpoints (0: only at the end; Table 15 uses 200,000)."""
    max_wall_s: float = 0.0
    """Stop early after this many seconds of wall time (0: no limit); for evidence runs on
    a shared CPU. The stop is recorded in `Trainer.stopped`."""

    def __post_init__(self) -> None:
        if self.total_env_steps < 1 or self.updates_per_call < 1 or self.utd_ratio < 0:
            raise ValueError(f"invalid TrainConfig {self}")


def _scale_action(action: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Map (-1, 1) to the env's [low, high] (the identity for the racing env)."""
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return (low + 0.5 * (np.asarray(action, np.float64) + 1.0) * (high - low)).astype(space.dtype)


def _episode_info(infos: dict, i: int) -> dict[str, float | str]:
    """Scalar entries (numbers, strings) of a vector env's info dict for env i (masked by
    "_key"), e.g. the racing env's lap_count, best_lap_s and termination reason."""
    out = {}
    for k, v in infos.items():
        if k.startswith("_") or k in ("final_obs", "final_info"):
            continue
        mask = infos.get(f"_{k}")
        if mask is not None and not bool(np.asarray(mask)[i]):
            continue
        arr = np.asarray(v)
        if arr.ndim == 1 and arr.dtype.kind in "biuf":
            out[f"info/{k}"] = float(arr[i])
        elif arr.ndim == 1 and arr.dtype.kind in "USO" and isinstance(arr[i], str):
            out[f"info/{k}"] = str(arr[i])
    return out


class Trainer:
    """Holds the agent state, replay, RNGs and counters; `run()` trains to the budget."""

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        cfg: SACConfig,
        train_cfg: TrainConfig,
        eval_env: gym.vector.VectorEnv | None = None,
        recorder: EpisodeRecorder | None = None,
        log: Callable[[dict], None] | None = None,
    ):
        self.env, self.eval_env, self.recorder = env, eval_env, recorder
        self.cfg, self.tcfg = cfg, train_cfg
        self.log = log or (lambda row: None)
        self.stepper = VectorStepper(env)
        self.space = env.single_action_space
        self.num_envs = env.num_envs
        self.obs_dim = int(np.prod(env.single_observation_space.shape))
        self.act_dim = int(np.prod(self.space.shape))
        self.state = agent.init(jax.random.PRNGKey(train_cfg.seed), cfg, self.obs_dim, self.act_dim)
        capacity = min(cfg.memory_size, train_cfg.total_env_steps)
        self.replay = ReplayBuffer(capacity, self.obs_dim, self.act_dim)
        self.nstep = NStepAssembler(
            self.num_envs, self.obs_dim, self.act_dim, cfg.n_step, cfg.gamma, cfg.tail_discount
        )
        self.rng = np.random.default_rng(train_cfg.seed)
        self.env_steps = 0
        self.update_debt = 0.0
        self.episodes: list[dict] = []  # one row per finished training episode
        self.evals: list[dict] = []  # one row per evaluation
        self._obs = None
        self.stopped = ""
        self.last_eval_episodes: list[dict] = []  # per-episode rows of the last evaluation

    # --- environment -------------------------------------------------------------------
    def _reset_env(self) -> None:
        self._obs = self.stepper.reset(seed=self.tcfg.seed + self.env_steps)
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, np.int64)
        self.nstep.reset()
        if self.recorder is not None:
            self.recorder.reset(self._obs)

    def _policy_action(self, obs: np.ndarray) -> np.ndarray:
        if self.env_steps < self.cfg.start_steps:
            return self.rng.uniform(-1.0, 1.0, (self.num_envs, self.act_dim)).astype(np.float32)
        key, sub = jax.random.split(self.state.key)
        self.state = self.state._replace(key=key)
        return np.asarray(agent.act(self.state.policy_params, obs, sub, self.cfg))

    def _env_step(self) -> None:
        obs = self._obs
        action = self._policy_action(obs)  # (N, A) in (-1, 1)
        env_action = _scale_action(action, self.space)
        step = self.stepper.step(env_action)
        active, done = step.active, step.done
        self.replay.add(
            self.nstep.push(
                obs, action, step.reward, step.final_obs, step.terminated, step.truncated, active
            )
        )
        if self.recorder is not None:
            self.recorder.record(env_action, step)
        self._ep_return[active] += step.reward[active]
        self._ep_length[active] += 1
        self.env_steps += int(active.sum())
        for i in np.flatnonzero(done):
            row = {
                "env_steps": self.env_steps,
                "return": float(self._ep_return[i]),
                "length": int(self._ep_length[i]),
                "terminated": bool(step.terminated[i]),
                **_episode_info(step.end_infos, i),
            }
            self.episodes.append(row)
            self.log({"kind": "episode", **row})
        self._ep_return[done] = 0.0
        self._ep_length[done] = 0
        self._obs = step.obs

    # --- learning ----------------------------------------------------------------------
    def _updates(self, num_new: int) -> dict | None:
        if self.env_steps < self.cfg.start_steps or len(self.replay) == 0:
            return None
        self.update_debt += self.tcfg.utd_ratio * num_new / self.cfg.update_interval
        k = self.tcfg.updates_per_call
        metrics = None
        while self.update_debt >= k:
            batches = self.replay.sample(self.rng, self.cfg.batch_size, k)
            if k == 1:
                batch = {name: v[0] for name, v in batches.items()}
                self.state, metrics = agent.update(self.state, self.cfg, batch)
            else:
                self.state, metrics = agent.update_many(self.state, self.cfg, batches)
            self.update_debt -= k
        return metrics

    def evaluate(self) -> dict:
        """Deterministic tanh(mu) actions until `eval_episodes` episodes have ended (spread
        over the eval env's copies); means of the return, length and numeric episode infos."""
        stepper = VectorStepper(self.eval_env)
        space = self.eval_env.single_action_space
        obs = stepper.reset(seed=10_000_019 + self.env_steps)
        ep_return = np.zeros(stepper.num_envs)
        ep_length = np.zeros(stepper.num_envs, np.int64)
        rows: list[dict] = []
        while len(rows) < self.tcfg.eval_episodes:
            action = agent.act(self.state.policy_params, obs, self.state.key, self.cfg, True)
            step = stepper.step(_scale_action(np.asarray(action), space))
            ep_return[step.active] += step.reward[step.active]
            ep_length[step.active] += 1
            for i in np.flatnonzero(step.done):
                info = _episode_info(step.end_infos, i)
                rows.append({"return": ep_return[i], "length": ep_length[i], **info})
            ep_return[step.done], ep_length[step.done] = 0.0, 0
            obs = step.obs
        rows = rows[: self.tcfg.eval_episodes]
        self.last_eval_episodes = rows
        out = {"env_steps": self.env_steps}
        for k, v in rows[0].items():
            if not isinstance(v, str):
                name = k.removeprefix("info/")
                out[f"eval/{name}_mean"] = float(np.mean([r.get(k, np.nan) for r in rows]))
        out["eval/return_min"] = float(min(r["return"] for r in rows))
        self.evals.append(out)
        self.log({"kind": "eval", **out})
        return out

    def run(
        self,
        checkpoint_path: str | Path | None = None,
        stop_after_eval: Callable[[dict], bool] | None = None,
        progress: Progress | None = None,
    ) -> None:
        """Train until `total_env_steps` (or `max_wall_s`, or `stop_after_eval(eval_row)`
        returns True); checkpoint every `checkpoint_interval` and at the end. `progress`
        (a pia.progress bar over env steps) is advanced as steps are taken."""
        t0 = time.perf_counter()
        self.stopped = "budget"
        self._reset_env()
        next_log = self.env_steps + self.tcfg.log_interval
        every = self.tcfg.eval_interval
        next_eval = (self.env_steps // every + 1) * every if every else None
        ckpt = self.tcfg.checkpoint_interval
        next_ckpt = (self.env_steps // ckpt + 1) * ckpt if ckpt else None
        while self.env_steps < self.tcfg.total_env_steps:
            before = self.env_steps
            self._env_step()
            metrics = self._updates(self.env_steps - before)
            if progress is not None:
                progress.update(self.env_steps - before, episodes=len(self.episodes))
            if self.env_steps >= next_log and metrics is not None:
                row = {k: float(v) for k, v in metrics.items()}
                row.update(
                    env_steps=self.env_steps,
                    wall_s=time.perf_counter() - t0,
                    update_step=int(self.state.update_step),
                )
                self.log({"kind": "train", **row})
                next_log = self.env_steps + self.tcfg.log_interval
            if next_eval is not None and self.eval_env is not None and self.env_steps >= next_eval:
                row = self.evaluate()
                next_eval += every
                if stop_after_eval is not None and stop_after_eval(row):
                    self.stopped = "stop_after_eval"
                    break
            if self.tcfg.max_wall_s and time.perf_counter() - t0 > self.tcfg.max_wall_s:
                self.stopped = "max_wall_s"
                break
            if next_ckpt is not None and checkpoint_path and self.env_steps >= next_ckpt:
                self.save(checkpoint_path)
                next_ckpt += ckpt
        if checkpoint_path:
            self.save(checkpoint_path)

    # --- checkpoints -------------------------------------------------------------------
    def _meta(self) -> dict:
        return {
            "kind": "pia.sac.train",
            "sac_config": self.cfg.to_dict(),
            "train_config": dataclasses.asdict(self.tcfg),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "env_steps": self.env_steps,
            "update_debt": self.update_debt,
            "replay_size": len(self.replay),
            "numpy_rng": self.rng.bit_generator.state,
            "episodes": self.episodes,
            "evals": self.evals,
        }

    def save(self, path: str | Path) -> None:
        """Agent state (params, optimiser states, key, counters) and replay contents."""
        tree = {"agent": self.state, "replay": self.replay.state_arrays()}
        checkpoint.save(path, tree, self._meta())

    def restore(self, path: str | Path) -> None:
        """Load a checkpoint written by `save` with the same configs; episodes restart."""
        meta = checkpoint.load_meta(path)
        if meta.get("kind") != "pia.sac.train":
            raise ValueError(f"{path}: not a SAC training checkpoint (kind={meta.get('kind')!r})")
        if SACConfig.from_dict(meta["sac_config"]) != self.cfg:
            raise ValueError(f"{path}: SAC config differs from the one this trainer was built with")
        if (meta["obs_dim"], meta["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(f"{path}: obs/act dims {meta['obs_dim']}/{meta['act_dim']} differ")
        size = int(meta["replay_size"])
        template = {
            "agent": self.state,
            "replay": {
                **{
                    k: np.zeros((size, *v.shape[1:]), np.float32)
                    for k, v in self.replay.data.items()
                },
                "pos": np.zeros((), np.int32),
            },
        }
        tree = checkpoint.load(path, template)
        self.state = agent.SACState(*tree["agent"])
        self.replay.load_arrays({k: np.asarray(v) for k, v in tree["replay"].items()})
        self.env_steps = int(meta["env_steps"])
        self.update_debt = float(meta["update_debt"])
        self.rng.bit_generator.state = meta["numpy_rng"]
        self.episodes, self.evals = list(meta["episodes"]), list(meta["evals"])


def generate_dataset(
    path: str | Path,
    env: gym.vector.VectorEnv,
    *,
    steps: int,
    seed: int = 0,
    meta_source: str = "ode",
    track_id: str | None = None,
    cfg: SACConfig | None = None,
    utd_ratio: float = 1.0,
    updates_per_call: int = 1,
    checkpoint_path: str | Path | None = None,
) -> dict:
    """The paper's dataset generator (Sec. 4.1): train SAC from scratch in `env` for `steps`
    env steps and log every finished episode (at the end also the open ones, as truncated)
    to the dataset at `path` (track and source ids in its meta; each episode's grip scale
    when `env` draws one, pia.collect.racing_episode_params). With `checkpoint_path`, an
    existing checkpoint is resumed first (episodes restart; episodes already in the dataset
    stay). Returns counts and the mean return."""
    from pia.store import DatasetWriter

    cfg = cfg or SACConfig()
    tcfg = TrainConfig(
        total_env_steps=steps, seed=seed, utd_ratio=utd_ratio, updates_per_call=updates_per_call
    )
    meta = racing_meta(
        env,
        meta_source,
        "sac",
        seed,
        track_id,
        sac_config=cfg.to_dict(),
        train_config=dataclasses.asdict(tcfg),
    )
    with DatasetWriter(path, meta) as writer:
        recorder = EpisodeRecorder(writer, env.num_envs, racing_episode_params(env))
        trainer = Trainer(env, cfg, tcfg, recorder=recorder)
        if checkpoint_path and Path(checkpoint_path).with_suffix(".json").exists():
            trainer.restore(checkpoint_path)
        label = f"sac {track_id or ''}".strip()
        with Progress(steps, label, initial=trainer.env_steps) as bar:
            trainer.run(checkpoint_path, progress=bar)
        recorder.flush_open()
    returns = [e["return"] for e in trainer.episodes]
    return {
        "episodes": recorder.episodes_written,
        "transitions": recorder.transitions_written,
        "env_steps": trainer.env_steps,
        "updates": int(trainer.state.update_step),
        "return_mean": float(np.mean(returns)) if returns else float("nan"),
    }
