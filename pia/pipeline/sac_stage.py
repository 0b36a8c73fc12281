"""Stage C of `--method sac`: SAC from scratch on the held-out task (Table 7 "SAC scratch").

No offline data and no pretraining. SAC (pia.sac, Table 15) trains online as pia.sac.train
trains it: uniformly random actions for the first `start_steps` transitions, n-step
transitions into its replay ring, `utd_ratio` updates per collected step *during* the episode
(not after it: SAC is not train-after-collect), uniform batches from the replay. The budget
is the finetuning stage's: `finetune.episodes` episodes capped at `finetune.max_episode_steps`,
each started from `episode_seed(cfg, k)` as the other methods' episodes are.

Resumable per episode: after episode K its summary (RUN/methods/sac/episodes/finetune-K.json)
is written, then RUN/methods/sac/checkpoints/sac-latest (agent state, replay contents, NumPy
generator state, step counters, `episodes_done`; pia.checkpoint). A crash inside an episode
restarts that episode from the checkpoint before it, from the same start: no episode counts
twice and none is lost.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from pia import checkpoint
from pia.env.actions import ACT_DIM
from pia.env.observation import OBS_DIM
from pia.pipeline.config import RunConfig
from pia.pipeline.finetune import episode_seed, episode_summary, make_env
from pia.pipeline.pretrain import namespaced
from pia.pipeline.rundir import RunDir, config_digest, write_json_atomic
from pia.progress import Progress

FORMAT = "pia.pipeline.sac/1"


class OnlineSAC:
    """Agent state, replay, n-step windows, RNG and counters of the online SAC run."""

    def __init__(self, cfg: RunConfig):
        from pia.sac import agent
        from pia.sac.nstep import NStepAssembler
        from pia.sac.replay import ReplayBuffer

        self.cfg, self.scfg = cfg, cfg.sac.config()
        f = cfg.finetune
        capacity = min(self.scfg.memory_size, f.episodes * f.max_episode_steps)
        self.replay = ReplayBuffer(capacity, OBS_DIM, ACT_DIM)
        self.nstep = NStepAssembler(1, OBS_DIM, ACT_DIM, self.scfg.n_step, self.scfg.gamma,
                                    self.scfg.tail_discount)  # fmt: skip
        self.state = agent.init(jax.random.PRNGKey(cfg.seed), self.scfg, OBS_DIM, ACT_DIM)
        self.rng = np.random.default_rng(cfg.seed + 3)
        self.env_steps, self.update_debt, self.episodes_done = 0, 0.0, 0

    def action(self, obs: np.ndarray) -> np.ndarray:
        """(1, A): uniform while fewer than start_steps transitions were collected, else a
        sample of the policy (pia.sac.train.Trainer._policy_action)."""
        from pia.sac import agent

        if self.env_steps < self.scfg.start_steps:
            return self.rng.uniform(-1.0, 1.0, (1, ACT_DIM)).astype(np.float32)
        key, sub = jax.random.split(self.state.key)
        self.state = self.state._replace(key=key)
        return np.asarray(agent.act(self.state.policy_params, obs[None], sub, self.scfg))

    def observe(self, obs, action, reward, next_obs, terminated, truncated) -> dict | None:
        """Store one transition and run the updates now due (Trainer._updates, K = 1)."""
        from pia.sac import agent

        one = np.ones(1, bool)
        self.replay.add(self.nstep.push(obs[None], action, np.array([reward]), next_obs[None],
                                        one & terminated, one & truncated))  # fmt: skip
        self.env_steps += 1
        if self.env_steps < self.scfg.start_steps or len(self.replay) == 0:
            return None
        self.update_debt += self.cfg.sac.utd_ratio / self.scfg.update_interval
        metrics = None
        while self.update_debt >= 1:
            batch = {k: v[0] for k, v in self.replay.sample(self.rng, self.scfg.batch_size).items()}
            self.state, metrics = agent.update(self.state, self.scfg, batch)
            self.update_debt -= 1
        return metrics

    def save(self, path, run: RunDir) -> None:
        meta = {
            "format": FORMAT,
            "sac_config": self.scfg.to_dict(),
            "config_sha256": config_digest(self.cfg),
            "env_steps": self.env_steps,
            "update_debt": self.update_debt,
            "episodes_done": self.episodes_done,
            "replay_size": len(self.replay),
            "numpy_rng": self.rng.bit_generator.state,
        }
        checkpoint.save(path, {"agent": self.state, "replay": self.replay.state_arrays()}, meta)

    def restore(self, path) -> None:
        """Load `save`'s checkpoint; ValueError naming it when it is not this run's."""
        from pia.sac.agent import SACState
        from pia.sac.config import SACConfig

        meta = checkpoint.load_meta(path)
        if meta.get("format") != FORMAT:
            raise ValueError(f"checkpoint {path}: format {meta.get('format')!r}, not {FORMAT!r}")
        if meta.get("config_sha256") != config_digest(self.cfg) or (
            SACConfig.from_dict(meta["sac_config"]) != self.scfg
        ):
            raise ValueError(
                f"checkpoint {path} was made with another run configuration: use a new "
                "--run-dir, or the options it was made with"
            )
        size = int(meta["replay_size"])
        data = {k: np.zeros((size, *v.shape[1:]), np.float32) for k, v in self.replay.data.items()}
        tree = checkpoint.load(
            path, {"agent": self.state, "replay": {**data, "pos": np.zeros((), np.int32)}}
        )
        self.state = SACState(*tree["agent"])
        self.replay.load_arrays({k: np.asarray(v) for k, v in tree["replay"].items()})
        self.env_steps, self.update_debt = int(meta["env_steps"]), float(meta["update_debt"])
        self.episodes_done = int(meta["episodes_done"])
        self.rng.bit_generator.state = meta["numpy_rng"]


def train_online(run: RunDir, cfg: RunConfig) -> dict:
    """`finetune.episodes` episodes of SAC from scratch on the held-out task, resumable."""
    f = cfg.finetune
    sac = OnlineSAC(cfg)
    latest = run.checkpoints / "sac-latest"
    if latest.with_suffix(".json").exists():
        sac.restore(latest)
    env = make_env(cfg)
    t0 = time.perf_counter()
    try:
        with Progress(f.episodes, "sac scratch", initial=sac.episodes_done) as bar:
            for k in range(sac.episodes_done, f.episodes):
                obs, info = env.reset(seed=episode_seed(cfg, k))
                sac.nstep.reset()
                terminated = truncated = False
                metrics = None
                while not (terminated or truncated):
                    action = sac.action(obs)
                    next_obs, reward, terminated, truncated, info = env.step(action[0])
                    metrics = sac.observe(obs, action, reward, next_obs, terminated,
                                          truncated) or metrics  # fmt: skip
                    obs = next_obs
                summary = {"episode": k, **episode_summary(env, info, terminated, truncated)}
                write_json_atomic(run.episodes / f"finetune-{k:04d}.json", summary)
                line = {"stage": "finetune", "episode": k, "env_steps": sac.env_steps}
                if metrics is not None:
                    line |= namespaced("train", {a: float(b) for a, b in metrics.items()})
                run.log(
                    line
                    | {
                        f"episode/{key}": summary[key]
                        for key in ("reason", "distance_m", "episode_return")
                        if key in summary
                    }
                )
                sac.episodes_done = k + 1
                sac.save(latest, run)
                bar.update(1, reason=summary.get("reason", "?"))
    finally:
        env.close()
    return {
        "episodes": f.episodes,
        "env_steps": sac.env_steps,
        "updates": int(sac.state.update_step),
        "wall_s": time.perf_counter() - t0,
    }
