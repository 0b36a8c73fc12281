"""Run a batched policy in a gymnasium vector env and append the finished episodes to a
`pia.store.DatasetWriter` (the dataset's meta carries the track and source ids).

Policy-agnostic: SAC (`pia.sac.train` records while it learns), the reference driver and any
`policy(obs (N, O), rng) -> action (N, A)` use the same stepping and recording code. Both
gymnasium autoreset modes are handled: with next-step autoreset the step after an episode
end only resets that env (its action is ignored and nothing is recorded); with same-step the
true final observation is taken from `infos["final_obs"]`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

Policy = Callable[[np.ndarray, np.random.Generator], np.ndarray]
"""obs (N, O) float32, rng -> action (N, A) in the env's action units."""
EpisodeParams = Callable[[], Mapping[str, np.ndarray]]
"""() -> {name: (N,) value of each env's current episode}: the per-episode parameters a
dataset records (pia.store.schema.EPISODE_PARAMS), read when an episode starts."""


def autoreset_mode(env: gym.vector.VectorEnv) -> gym.vector.AutoresetMode:
    """The env's autoreset mode (gymnasium default: next-step); disabled is refused."""
    mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
    mode = gym.vector.AutoresetMode(mode) if isinstance(mode, str) else mode
    if mode == gym.vector.AutoresetMode.DISABLED:
        raise ValueError("vector env autoreset is disabled; use next-step or same-step")
    return mode


@dataclass(frozen=True)
class VectorStep:
    """One vector step, normalised over autoreset modes. All arrays have leading axis N."""

    obs: np.ndarray  # (N, O) where each env continues from (a reset obs after an end)
    final_obs: np.ndarray  # (N, O) the observation the step led to (true final obs at ends)
    reward: np.ndarray  # (N,) float64
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    active: np.ndarray  # (N,) bool: a real transition (False on a next-step reset)
    started: np.ndarray  # (N,) bool: a new episode starts at `obs`
    infos: dict

    @property
    def done(self) -> np.ndarray:
        return self.active & (self.terminated | self.truncated)

    @property
    def end_infos(self) -> dict:
        """The infos describing the ended episodes (same-step autoreset: "final_info")."""
        return self.infos.get("final_info", self.infos)


class VectorStepper:
    """Wraps a vector env; `reset(seed)` -> obs (N, O), `step(action)` -> VectorStep."""

    def __init__(self, env: gym.vector.VectorEnv):
        self.env = env
        self.mode = autoreset_mode(env)
        self.num_envs = env.num_envs
        self._pending_reset = np.zeros(self.num_envs, bool)

    def reset(self, seed: int | None = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        self._pending_reset[:] = False
        return self._flat(obs)

    def _flat(self, obs) -> np.ndarray:
        return np.asarray(obs, np.float32).reshape(self.num_envs, -1)

    def step(self, action: np.ndarray) -> VectorStep:
        obs, reward, terminated, truncated, infos = self.env.step(action)
        obs = self._flat(obs)
        reward = np.asarray(reward, np.float64)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        active = ~self._pending_reset
        done = active & (terminated | truncated)
        final_obs = obs
        if self.mode == gym.vector.AutoresetMode.SAME_STEP:
            started = done
            if done.any():
                final_obs = obs.copy()
                for i in np.flatnonzero(done):
                    final_obs[i] = np.asarray(infos["final_obs"][i], np.float32).reshape(-1)
        else:
            started = ~active
            self._pending_reset = done
        if not np.all(np.isfinite(reward[active])) or not np.all(np.isfinite(final_obs[active])):
            raise ValueError("env returned a non-finite reward or observation")
        return VectorStep(obs, final_obs, reward, terminated, truncated, active, started, infos)


class EpisodeRecorder:
    """Per-env episode buffers; each finished episode is committed to `writer` whole, with
    the values `episode_params` gave when it started (None: the dataset records none)."""

    def __init__(self, writer, num_envs: int, episode_params: EpisodeParams | None = None):
        self.writer = writer
        self.num_envs = num_envs
        self.episode_params = episode_params
        self.episodes_written = 0
        self.transitions_written = 0
        self._obs: list[list[np.ndarray]] = [[] for _ in range(num_envs)]
        self._act: list[list[np.ndarray]] = [[] for _ in range(num_envs)]
        self._rew: list[list[float]] = [[] for _ in range(num_envs)]
        self._params: list[dict[str, float] | None] = [None] * num_envs

    def reset(self, obs: np.ndarray) -> None:
        """Start a fresh episode in every env at obs (N, O); open episodes are dropped."""
        for i in range(self.num_envs):
            self._start(i, obs[i])

    def _start(self, i: int, obs0: np.ndarray) -> None:
        self._obs[i], self._act[i], self._rew[i] = [np.array(obs0, np.float32)], [], []
        if self.episode_params is not None:  # the env has reset env i: its new episode's
            self._params[i] = {k: float(v[i]) for k, v in self.episode_params().items()}

    def record(self, action: np.ndarray, step: VectorStep) -> None:
        """Append the step's transitions (action (N, A) as sent to the env)."""
        for i in np.flatnonzero(step.active):
            self._act[i].append(np.array(action[i], np.float32))
            self._rew[i].append(float(step.reward[i]))
            self._obs[i].append(step.final_obs[i].copy())
            if step.terminated[i] or step.truncated[i]:
                self._commit(i, bool(step.terminated[i]), bool(step.truncated[i]))
        for i in np.flatnonzero(step.started):
            self._start(i, step.obs[i])

    def flush_open(self) -> None:
        """Commit every open episode as truncated (the step budget ended mid-episode), so
        a generator's last, usually best, episodes are not lost."""
        for i in range(self.num_envs):
            if self._rew[i]:
                self._commit(i, terminated=False, truncated=True)
                self._start(i, self._obs[i][-1])

    def _commit(self, i: int, terminated: bool, truncated: bool) -> None:
        """Write env i's buffered episode to the store."""
        self.writer.add_episode(
            np.stack(self._obs[i]),
            np.stack(self._act[i]),
            np.asarray(self._rew[i], np.float32),
            terminated,
            truncated,
            self._params[i],
        )
        self.episodes_written += 1
        self.transitions_written += len(self._rew[i])


def collect(
    env: gym.vector.VectorEnv,
    policy: Policy,
    writer,
    *,
    num_steps: int | None = None,
    num_episodes: int | None = None,
    seed: int = 0,
    episode_params: EpisodeParams | None = None,
) -> dict[str, float]:
    """Step `policy` in `env` until `num_steps` transitions or `num_episodes` episodes have
    been committed to `writer` (at least one budget is required); unfinished episodes at the
    end are dropped (a dataset holds whole episodes). `episode_params`: what each episode
    records besides its steps (`racing_episode_params`). Returns counts and the mean return.
    """
    if num_steps is None and num_episodes is None:
        raise ValueError("collect: give num_steps or num_episodes")
    for name, v in (("num_steps", num_steps), ("num_episodes", num_episodes)):
        if v is not None and v < 1:
            raise ValueError(f"collect: {name} must be >= 1, got {v}")
    rng = np.random.default_rng(seed)
    stepper = VectorStepper(env)
    recorder = EpisodeRecorder(writer, env.num_envs, episode_params)
    obs = stepper.reset(seed=seed)
    recorder.reset(obs)
    returns: list[float] = []
    ep_return = np.zeros(env.num_envs)
    steps = 0

    def budget_left() -> bool:
        if num_steps is not None and recorder.transitions_written >= num_steps:
            return False
        return num_episodes is None or recorder.episodes_written < num_episodes

    while budget_left():
        action = np.asarray(policy(obs, rng))
        if action.shape != (env.num_envs, *env.single_action_space.shape):
            raise ValueError(
                f"policy returned action shape {action.shape}, expected "
                f"{(env.num_envs, *env.single_action_space.shape)}"
            )
        if not np.all(np.isfinite(action)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(action))[0])
            raise ValueError(f"policy returned a non-finite action at index {bad}")
        step = stepper.step(action)
        recorder.record(action, step)
        ep_return[step.active] += step.reward[step.active]
        returns.extend(ep_return[step.done].tolist())
        ep_return[step.done] = 0.0
        steps += int(step.active.sum())
        obs = step.obs
    return {
        "episodes": recorder.episodes_written,
        "transitions": recorder.transitions_written,
        "env_steps": steps,
        "return_mean": float(np.mean(returns)) if returns else float("nan"),
    }


def _core(env):
    return env.unwrapped.core if hasattr(env, "unwrapped") else env.core


def racing_episode_params(env) -> EpisodeParams | None:
    """The per-episode parameters of a `RacingVectorEnv`: each car's grip scale when its
    config draws one (EnvConfig.grip_scale_range), else None (nothing to record)."""
    core = _core(env)
    return (lambda: {"grip": core.grip_scale()}) if core.cfg.grip_family else None


def racing_meta(env, source_id: str, policy: str, seed: int, track_id: str | None = None, **extra):
    """DatasetMeta for episodes of a `RacingVectorEnv` (track and dynamics read from its core).
    With a grip family (EnvConfig.grip_scale_range) the meta records the grip per episode
    (episode_params, fed by `racing_episode_params`) and the range in extra, and rules other
    than the defaults in extra["env_rules"] (pia.env.config.changed_rules); without either
    it is the meta of before, field for field."""
    import pia
    from pia.env.actions import ACTION_SEMANTICS
    from pia.env.config import changed_rules
    from pia.env.observation import LAYOUT_NAME, OBS_DIM
    from pia.store import DatasetMeta

    core = _core(env)
    family = core.cfg.grip_family
    if family:
        extra = {**extra, "grip_scale_range": list(core.cfg.grip_scale_range)}
    rules = changed_rules(core.cfg)
    if rules:  # the env's rules where they are not the defaults (reward, termination, ...)
        extra = {**extra, "env_rules": rules}
    return DatasetMeta(
        obs_layout=LAYOUT_NAME,
        obs_dim=OBS_DIM,
        act_dim=3,
        action_semantics=ACTION_SEMANTICS,
        track_id=track_id or core.track.name,
        source_id=source_id,
        surface=core.cfg.surface,
        dynamics=core.dynamics.name,
        dynamics_digest=core.dynamics.params_digest(),
        policy=policy,
        seed=seed,
        code_version=pia.__version__,
        extra=extra,
        episode_params=("grip",) if family else (),
    )
