"""Evidence tool: a train-after-collect online loop for a gymnasium env with a Box action
space (Section 3.4), for the Pendulum checks (bench/tdmpc2_pendulum.py, bench/fowm_pendulum.py).

No update runs while an episode is being collected: after each episode the agent makes
utd * len(episode) updates (and seed_steps updates at once when the random seeding phase ends,
as [T]). Training sequences are drawn strictly from within one episode. Used for the Pendulum
evidence; the package has one online loop, the racing pipeline's (pia/pipeline/finetune.py),
so this one lives with the scripts that use it (it moved here from pia/tdmpc2/online.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import jax
import numpy as np

from pia.tdmpc2 import agent
from pia.tdmpc2.config import TDMPC2Config


@dataclass(frozen=True)
class OnlineConfig:
    """Budget and schedule of the online loop."""

    total_steps: int = 10_000
    """Environment steps to collect (the budget)."""
    seed_steps: int = 1_000
    """Initial steps with uniform random actions before the first update."""
    utd: float = 1.0
    """Updates per collected environment step."""
    eval_every: int = 2_000
    """Environment steps between evaluations (deterministic planner, no exploration noise)."""
    eval_episodes: int = 3
    """Episodes per evaluation."""
    seed: int = 0
    """Seed of the agent key, the env resets and the sampler."""


class EpisodeBuffer:
    """Whole episodes in memory; samples (H+1)-step windows that never cross an episode end.

    Produces the store's SequenceSampler dict (reference/interfaces.md), batch-major.
    """

    def __init__(self, horizon: int):
        self.horizon = horizon
        self.episodes: list[dict[str, np.ndarray]] = []

    def add_episode(self, obs, action, reward, terminated: bool, track_id=0, source_id=0):
        """obs (T+1, D), action (T, A) in [-1, 1], reward (T,); episodes shorter than H skip."""
        obs, action, reward = (np.asarray(x, np.float32) for x in (obs, action, reward))
        T = reward.shape[0]
        if obs.shape[0] != T + 1 or action.shape[0] != T:
            raise ValueError(f"episode lengths disagree: obs {obs.shape}, action {action.shape}")
        if T < self.horizon:
            return
        term = np.zeros(T, np.float32)
        term[-1] = float(terminated)
        self.episodes.append(
            dict(
                obs=obs,
                action=action,
                reward=reward,
                terminated=term,
                track_id=track_id,
                source_id=source_id,
            )
        )

    @property
    def num_steps(self) -> int:
        return sum(e["reward"].shape[0] for e in self.episodes)

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        """Uniform over all valid windows: episode chosen by its number of start positions."""
        H = self.horizon
        starts = np.array([e["reward"].shape[0] - H + 1 for e in self.episodes])
        ep = rng.choice(len(starts), size=batch_size, p=starts / starts.sum())
        t0 = (rng.random(batch_size) * starts[ep]).astype(np.int64)
        rows = [self.episodes[i] for i in ep]
        return {
            "obs": np.stack([r["obs"][t : t + H + 1] for r, t in zip(rows, t0, strict=True)]),
            "action": np.stack([r["action"][t : t + H] for r, t in zip(rows, t0, strict=True)]),
            "reward": np.stack([r["reward"][t : t + H] for r, t in zip(rows, t0, strict=True)]),
            "terminated": np.stack(
                [r["terminated"][t : t + H] for r, t in zip(rows, t0, strict=True)]
            ),
            "track_id": np.array([r["track_id"] for r in rows], np.int32),
            "source_id": np.array([r["source_id"] for r in rows], np.int32),
        }


def _to_env(action: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Map [-1, 1] to the Box bounds."""
    return space.low + 0.5 * (action + 1.0) * (space.high - space.low)


def run_episode(env, state, cfg, seed: int, explore: bool, rng=None):
    """One episode; random actions if `rng` is given, else the planner. Returns the state and
    (obs (T+1, D), action (T, A), reward (T,), terminated)."""
    obs, _ = env.reset(seed=seed)
    act_dim = env.action_space.shape[0]
    mean = agent.initial_mean(cfg, 1, act_dim)
    obs_l, act_l, rew_l = [obs], [], []
    first, done, terminated = True, False, False
    while not done:
        if rng is not None:
            a = rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
        else:
            state, out = agent.act(state, cfg, obs[None], [0], [0], mean, [first], explore)
            a, mean = np.asarray(out.action[0]), np.asarray(out.mean)
        obs, r, terminated, truncated, _ = env.step(_to_env(a, env.action_space))
        obs_l.append(obs)
        act_l.append(a)
        rew_l.append(r)
        first, done = False, terminated or truncated
    return state, (np.array(obs_l), np.array(act_l), np.array(rew_l), bool(terminated))


def run_online(
    make_env: Callable[[], gym.Env],
    cfg: TDMPC2Config,
    ocfg: OnlineConfig,
    log: Callable[[dict], None] = print,
):
    """Learn online; returns (state, history of eval records)."""
    env, eval_env = make_env(), make_env()
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    state = agent.init(jax.random.PRNGKey(ocfg.seed), cfg, obs_dim, act_dim)
    rng = np.random.default_rng(ocfg.seed)
    buffer = EpisodeBuffer(cfg.horizon)
    steps, episode, trained, next_eval = 0, 0, False, ocfg.eval_every
    history, t_start = [], time.time()
    while steps < ocfg.total_steps:
        seeding = steps < ocfg.seed_steps
        t0 = time.time()
        state, ep = run_episode(
            env, state, cfg, ocfg.seed + episode, True, rng if seeding else None
        )
        t_collect = time.time() - t0
        buffer.add_episode(*ep)
        T = len(ep[2])
        steps, episode = steps + T, episode + 1
        n_updates = 0
        if steps >= ocfg.seed_steps:
            n_updates = int(round(ocfg.utd * (steps if not trained else T)))
            trained = True
        t0 = time.time()
        metrics = {}
        for _ in range(n_updates):
            state, metrics = agent.update(state, cfg, buffer.sample(rng, cfg.batch_size))
        log(
            {
                "step": steps,
                "episode": episode,
                "train/return": float(np.sum(ep[2])),
                "time/collect_s": t_collect,
                "time/update_s": time.time() - t0,
                "time/total_s": time.time() - t_start,
                "updates": n_updates,
                **{k: float(v) for k, v in metrics.items()},
            }
        )
        if steps >= next_eval or steps >= ocfg.total_steps:
            next_eval += ocfg.eval_every
            returns = []
            for i in range(ocfg.eval_episodes):
                state, ev = run_episode(eval_env, state, cfg, 10_000 + i, explore=False)
                returns.append(float(np.sum(ev[2])))
            record = {
                "step": steps,
                "eval/return_mean": float(np.mean(returns)),
                "eval/returns": returns,
                "time/total_s": time.time() - t_start,
            }
            history.append(record)
            log(record)
    return state, history
