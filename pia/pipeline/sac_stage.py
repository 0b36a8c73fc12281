"""Stage C of `--method sac`: SAC from scratch on the held-out task (Table 7 "SAC scratch");
and both stages of `--method sac-ode` (Table 13 "SAC + ODE", F.8).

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

SAC + ODE (F.8: "a short offline warm-start stage consisting of 50,000 steps gradient
updates on ODE data, and then ... the standard online SAC training procedure ... no simulator
data is ever mixed into the online replay buffer"): stage B (`warm_start`) runs
`sac.warm_start_steps` SAC updates from `init(PRNGKey(seed))` on n-step transitions of the
ODE datasets of B_offline (pia.store.TransitionSampler with SAC's n_step and gamma), resumable
at `pretrain.checkpoint_every`; stage C is the loop above from that agent with an empty
replay. One choice the paper leaves open: the warm-started policy acts from the first step
(no `start_steps` of uniform actions, which would discard the prior), and updates begin once
the replay holds one batch.
"""

from __future__ import annotations

import json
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
WARM_FORMAT = "pia.pipeline.sac_warm_start/1"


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
        self.warm = False  # a warm-started agent (sac-ode): acts at once, no uniform phase

    def start_from(self, state) -> None:
        """Begin from a warm-started agent (`warm_start`'s output) instead of the initial one."""
        self.state, self.warm = state, True

    @property
    def _collecting(self) -> bool:
        """Still in the uniform-action phase (no updates yet): scratch SAC's `start_steps`."""
        return not self.warm and self.env_steps < self.scfg.start_steps

    def action(self, obs: np.ndarray) -> np.ndarray:
        """(1, A): uniform while fewer than start_steps transitions were collected, else a
        sample of the policy (pia.sac.train.Trainer._policy_action)."""
        from pia.sac import agent

        if self._collecting:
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
        least = self.scfg.batch_size if self.warm else 1
        if self._collecting or len(self.replay) < least:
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


def warm_start(run: RunDir, cfg: RunConfig) -> dict:
    """Stage B of SAC + ODE: `sac.warm_start_steps` SAC updates on the ODE datasets of
    B_offline, resumable; writes RUN/methods/sac-ode/checkpoints/warm-start."""
    from pia.pipeline.buffer import obs_masks, offline_sources, open_offline
    from pia.pipeline.pretrain import rng_from_state, rng_state
    from pia.sac import agent
    from pia.sac.agent import BATCH_KEYS, SACState
    from pia.store import TransitionSampler

    final, latest = run.checkpoints / "warm-start", run.checkpoints / "warm-start-latest"
    n = cfg.sac.warm_start_steps
    if final.with_suffix(".json").exists():
        return {"resumed": "done", "steps": n}
    scfg = cfg.sac.config()
    datasets = open_offline(run, cfg.seed, offline_sources(cfg))
    sampler = TransitionSampler(datasets, n_step=scfg.n_step, gamma=scfg.gamma,
                                obs_masks=obs_masks(cfg))  # fmt: skip
    record = _warm_record(run, cfg, scfg)
    state = agent.init(jax.random.PRNGKey(cfg.seed), scfg, OBS_DIM, ACT_DIM)
    rng, start = np.random.default_rng(cfg.seed + 1), 0
    if latest.with_suffix(".json").exists():
        meta = _check_warm(latest, record)
        state = SACState(*checkpoint.load(latest, {"agent": state})["agent"])
        rng, start = rng_from_state(meta["sampler_rng"], f"checkpoint {latest}"), meta["step"]

    def save(path, step, state):
        meta = {**record, "step": step, "sampler_rng": rng_state(rng)}
        checkpoint.save(path, {"agent": state}, meta)

    p, t0 = cfg.pretrain, time.perf_counter()
    with Progress(n, "sac + ode warm start", initial=start) as bar:
        for step in range(start + 1, n + 1):
            batch = sampler.sample(rng, scfg.batch_size)
            state, info = agent.update(state, scfg, {k: batch[k] for k in BATCH_KEYS})
            if step % p.log_every == 0 or step == n:
                info = {k: float(v) for k, v in info.items()}
                run.log({"stage": "pretrain", "step": step, **namespaced("train", info)})
                bar.update(step - bar.count)
            if step % p.checkpoint_every == 0 or step == n:
                save(latest, step, state)
    save(final, n, state)
    return {"steps": n, "wall_s": time.perf_counter() - t0}


def _warm_record(run: RunDir, cfg: RunConfig, scfg) -> dict:
    """What a warm-start checkpoint records of its inputs (and `_check_warm` compares)."""
    from pia.pipeline.pretrain import provenance

    return {"format": WARM_FORMAT, "sac_config": scfg.to_dict(), **provenance(run, cfg)}


def _check_warm(path, record: dict) -> dict:
    """The warm-start checkpoint's meta; ValueError naming it when it is not this run's."""
    meta = checkpoint.load_meta(path)
    record = json.loads(json.dumps(record))  # as read back: tuples become lists
    for key in ("format", "sac_config", "config_sha256", "buffer_sha256"):
        if meta.get(key) != record[key]:
            raise ValueError(
                f"checkpoint {path} was made with another {key} than this run's: use a new "
                "--run-dir, or the options it was made with"
            )
    return meta


def load_warm_start(run: RunDir, cfg: RunConfig, sac: OnlineSAC) -> None:
    """Start `sac` from stage B's warm-started agent (SAC + ODE)."""
    from pia.sac.agent import SACState

    final = run.checkpoints / "warm-start"
    if not final.with_suffix(".json").exists():
        raise FileNotFoundError(
            f"no warm-start checkpoint in {run.checkpoints}: run `cli.py pretrain --method "
            "sac-ode` first"
        )
    _check_warm(final, _warm_record(run, cfg, sac.scfg))
    sac.start_from(SACState(*checkpoint.load(final, {"agent": sac.state})["agent"]))


def train_online(run: RunDir, cfg: RunConfig) -> dict:
    """`finetune.episodes` episodes of online SAC on the held-out task, resumable: from
    scratch (`--method sac`) or from the warm start (`--method sac-ode`)."""
    f = cfg.finetune
    sac = OnlineSAC(cfg)
    if cfg.method == "sac-ode":
        load_warm_start(run, cfg, sac)
    latest = run.checkpoints / "sac-latest"
    if latest.with_suffix(".json").exists():
        sac.restore(latest)
    env = make_env(cfg)
    t0 = time.perf_counter()
    label = "sac + ode" if sac.warm else "sac scratch"
    try:
        with Progress(f.episodes, label, initial=sac.episodes_done) as bar:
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
