"""Stage B of Algorithm 1: offline pretraining of the planning agent on B_offline, resumable.

The agent is the method's `PlannerAgent` (pia.pipeline.methods): TD-MPC2 for PIA-MBRL, FOWM
for the FOWM baseline; both train on sequence batches of the datasets the method uses.

Every `checkpoint_every` updates the agent state (params, optimiser states, RNG key,
running scale, step) and the sampler's RNG state are written to
RUN/checkpoints/pretrain-latest; a rerun continues from there with the same batches it
would have drawn (bit-identical on the same machine). With `keep_every` (`--keep-every`)
the state is also kept every that many updates as RUN/checkpoints/pretrain-step-NNNNNN, to
study how the planner changes over pretraining; the result does not depend on it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from pia.env.actions import ACT_DIM
from pia.env.observation import OBS_DIM
from pia.pipeline.buffer import (
    SOURCES,
    buffer_digest,
    obs_masks,
    offline_sources,
    open_offline,
    track_vocab,
)
from pia.pipeline.config import RunConfig
from pia.pipeline.rundir import RunDir, config_digest, write_json_atomic
from pia.progress import Progress

if TYPE_CHECKING:
    from pia.pipeline.methods import AgentAdapter


def agent_config(cfg: RunConfig):
    """The agent config of this run's method (TDMPC2Config for 'pia' and 'pia-ac': preset
    + the paper's switches + one-hot slots; FOWMConfig for 'fowm'; IQLConfig for 'iql')."""
    from pia.pipeline.methods import agent_adapter

    return agent_adapter(cfg).config


def rng_state(rng: np.random.Generator) -> dict:
    return rng.bit_generator.state


def rng_from_state(state: dict, where: str = "checkpoint") -> np.random.Generator:
    """The generator saved by `rng_state`; ValueError naming `where` if it is not one."""
    rng = np.random.default_rng()
    try:
        rng.bit_generator.state = state
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{where}: sampler_rng is not a saved NumPy RNG state ({err})") from None
    return rng


def sequence_sampler(datasets, cfg: RunConfig, horizon: int):
    from pia.store import SequenceSampler

    return SequenceSampler(
        datasets, horizon, track_vocab=track_vocab(cfg), source_vocab=list(SOURCES),
        obs_masks=obs_masks(cfg),
    )  # fmt: skip


def provenance(run: RunDir, cfg: RunConfig) -> dict:
    """What a checkpoint records of its inputs: the run config's and B_offline's digests
    (the latter only for a method that reads B_offline) and the track vocabulary (one-hot
    slots); `check_provenance` compares them on resume."""
    from pia.pipeline.methods import needs_buffer

    return {
        "config_sha256": config_digest(cfg),
        **({"buffer_sha256": buffer_digest(run)} if needs_buffer(cfg.method) else {}),
        "track_vocab": track_vocab(cfg),
    }


def check_provenance(path, meta: dict, run: RunDir, cfg: RunConfig, keys: tuple) -> None:
    """Refuse to continue from (or evaluate) a checkpoint whose recorded inputs (`keys` of
    `provenance`) differ from this run's; keys it lacks (older checkpoints) are skipped."""
    vocab = track_vocab(cfg)
    slots = (
        meta.get("config", {}).get("num_tracks") if isinstance(meta.get("config"), dict) else None
    )
    if slots is not None and slots != len(vocab):
        raise ValueError(
            f"checkpoint {path} has {slots} track slots; this run's configuration has "
            f"{len(vocab)} tracks {vocab}: it belongs to another experiment"
        )
    now = {"track_vocab": vocab}
    if "config_sha256" in keys:
        now["config_sha256"] = config_digest(cfg)
    from pia.pipeline.methods import needs_buffer

    if "buffer_sha256" in keys and needs_buffer(cfg.method):
        now["buffer_sha256"] = buffer_digest(run)
    what = {
        "config_sha256": "run configuration",
        "buffer_sha256": "B_offline (buffer.json)",
        "track_vocab": "track vocabulary",
    }
    for key, name in what.items():
        if key in keys and key in meta and key in now and meta[key] != now[key]:
            raise ValueError(
                f"checkpoint {path} was made with another {name} than this run's "
                f"({meta[key]!r} there, {now[key]!r} here): use a new --run-dir, or the "
                "inputs it was made with"
            )


RESUME_KEYS = ("config_sha256", "buffer_sha256", "track_vocab")
"""What a resumed stage compares: the checkpoint must come from this run and B_offline."""


def load_agent(path, run: RunDir, cfg: RunConfig, keys: tuple = RESUME_KEYS):
    """(state, agent config, meta) of a checkpoint of the method's planner, checked against
    the run (`keys`, see `check_provenance`); ValueError naming the checkpoint when a file of
    it is damaged or belongs to another agent."""
    from pia import checkpoint
    from pia.pipeline.methods import agent_adapter

    planner = agent_adapter(cfg)
    agent = planner.module
    try:
        meta = checkpoint.load_meta(path)
        state, tcfg = agent.load(path)
    except (KeyError, TypeError, ValueError) as err:
        msg = f"{type(err).__name__}: {err}" if isinstance(err, KeyError) else str(err)
        if str(path) not in msg:
            msg = f"checkpoint {path}: {msg}"
        raise ValueError(f"{msg} (damaged or not a pia.{planner.name} checkpoint?)") from None
    check_provenance(path, meta, run, cfg, keys)
    return state, tcfg, meta


def offline_sampler(datasets, cfg: RunConfig, adapter):
    """The sampler of the agent's batches: sequences of its horizon (planners) or 1-step
    transitions discounted with its gamma (IQL: discount = gamma (1 - terminated))."""
    if adapter.batch == "sequence":
        return sequence_sampler(datasets, cfg, adapter.config.horizon)
    from pia.store import TransitionSampler

    return TransitionSampler(datasets, n_step=1, gamma=adapter.config.gamma,
                             track_vocab=track_vocab(cfg), source_vocab=list(SOURCES),
                             obs_masks=obs_masks(cfg))  # fmt: skip


@dataclass(frozen=True)
class Pretraining:
    """What one run's stage B draws on: its agent, B_offline sampler, probe states and the
    provenance its checkpoints record (`open_pretraining`; pretrain_many holds S of them)."""

    run: RunDir
    cfg: RunConfig
    planner: AgentAdapter
    sampler: Any
    probes: dict
    record: dict

    @property
    def latest(self) -> Path:
        return self.run.checkpoints / "pretrain-latest"

    @property
    def final(self) -> Path:
        return self.run.checkpoints / "pretrained"

    def begin(self, state) -> None:
        """Record the resolved agent config (preset + flags + derived counts) for readers
        of the run, and the initial agent's probes when starting at step 0."""
        write_json_atomic(self.run.stage_root / "agent.json", self.planner.config.to_dict())
        if int(state.step) == 0:
            self.run.log({"stage": "pretrain", "step": 0, **self.probe_log(state)})

    def probe_log(self, state) -> dict:
        from pia.pipeline.probes import probe_log

        return probe_log(state, self.planner.config, self.probes)

    def log(self, step: int, state, info: dict) -> dict:
        """Write the metric line of `step`; returns what the progress bar shows."""
        info = {k: float(v) for k, v in info.items()}
        probe = self.probe_log(state)
        self.run.log({"stage": "pretrain", "step": step, **namespaced("train", info), **probe})
        return {k.split("/")[-1]: info[k] for k in ("train/wm_loss", "train/pi_q_mean",
                "fowm/wm_loss") if k in info}  # fmt: skip

    def snapshot(self, step: int) -> Path:
        """Where `--keep-every` keeps the state after `step` updates."""
        return self.run.checkpoints / f"pretrain-step-{step:06d}"

    def save(
        self, state, rng: np.random.Generator, final: bool = False, kept: int | None = None
    ) -> None:
        """pretrain-latest (the resume point); `final`: pretrained, the stage's output;
        `kept`: the snapshot of that step (`snapshot`), a checkpoint like the others."""
        agent, tcfg = self.planner.module, self.planner.config
        stage = {"stage": "pretrained"} if final else {}
        stage = {"stage": "pretrain-snapshot"} if kept is not None else stage
        path = self.final if final else self.latest if kept is None else self.snapshot(kept)
        agent.save(path, state, tcfg, {"sampler_rng": rng_state(rng), **stage, **self.record})


def open_pretraining(
    run: RunDir, cfg: RunConfig
) -> tuple[Pretraining, Any, np.random.Generator] | None:
    """(stage, agent state, sampler RNG) to continue from, read and checked without writing
    anything: pretrain-latest if there is one, else `init(PRNGKey(seed))` and
    `default_rng(seed + 1)`; None when the stage is done (pretrained.json exists)."""
    from pia.pipeline.methods import agent_adapter
    from pia.pipeline.probes import build_probes

    planner = agent_adapter(cfg)
    sampler = offline_sampler(open_offline(run, cfg.seed, offline_sources(cfg)), cfg, planner)
    if (run.checkpoints / "pretrained.json").exists():
        return None
    probes = build_probes(cfg, sampler) if planner.probes else {}
    stage = Pretraining(run, cfg, planner, sampler, probes, provenance(run, cfg))
    if stage.latest.with_suffix(".json").exists():
        state, _, meta = load_agent(stage.latest, run, cfg)
        rng = rng_from_state(meta.get("sampler_rng"), f"checkpoint {stage.latest}")
    else:
        key = jax.random.PRNGKey(cfg.seed)
        state = planner.module.init(key, planner.config, OBS_DIM, ACT_DIM)
        rng = np.random.default_rng(cfg.seed + 1)
    return stage, state, rng


def check_keep_every(keep_every: int) -> None:
    """`--keep-every`: 0 (keep no snapshot) or a positive number of updates."""
    if isinstance(keep_every, bool) or not isinstance(keep_every, int) or keep_every < 0:
        raise ValueError(f"--keep-every {keep_every!r}: give 0 (none) or a positive integer")


def pretrain(run: RunDir, cfg: RunConfig, keep_every: int = 0) -> dict:
    """Run N_pre updates on batches from B_offline (Algorithm 1 lines 8-11) with the
    method's agent (pia.pipeline.methods.agent_adapter), on the datasets of its sources;
    `keep_every` > 0 also keeps the state every that many updates (module docstring)."""
    check_keep_every(keep_every)
    opened = open_pretraining(run, cfg)
    if opened is None:
        from pia.pipeline.methods import agent_adapter

        done = {"resumed": "done", "steps": agent_adapter(cfg).steps}
        if keep_every:
            done["note"] = "--keep-every: stage B was already done here, so nothing was kept"
        return done
    stage, state, rng = opened
    stage.begin(state)
    agent, tcfg = stage.planner.module, stage.planner.config
    start, p, n_pre = int(state.step), cfg.pretrain, stage.planner.steps
    t0 = time.perf_counter()
    with Progress(n_pre, f"pretrain {cfg.method}", initial=start) as bar:
        for step in range(start + 1, n_pre + 1):
            batch = stage.sampler.sample(rng, tcfg.batch_size)
            state, info = agent.update(state, tcfg, batch)
            if step % p.log_every == 0 or step == n_pre:
                bar.update(step - bar.count, **stage.log(step, state, info))
            if keep_every and step % keep_every == 0:
                stage.save(state, rng, kept=step)
            if step % p.checkpoint_every == 0 or step == n_pre:
                stage.save(state, rng)
    stage.save(state, rng, final=True)
    return {"steps": n_pre, "wall_s": time.perf_counter() - t0}


def initial_checkpoint(run: RunDir, cfg: RunConfig) -> dict:
    """Stage B of TD-MPC2 scratch (Table 9's SCRATCH, Section 4.2's TD-MPC2-scratch): no
    offline data and no update. The agent as pretraining would start it (`init(PRNGKey(seed))`)
    is saved as the 'pretrained' checkpoint finetuning starts from, so stage C is the same
    code for every planner."""
    from pia.pipeline.methods import agent_adapter

    final = run.checkpoints / "pretrained"
    if final.with_suffix(".json").exists():
        return {"resumed": "done", "steps": 0}
    planner = agent_adapter(cfg)
    state = planner.module.init(jax.random.PRNGKey(cfg.seed), planner.config, OBS_DIM, ACT_DIM)
    write_json_atomic(run.stage_root / "agent.json", planner.config.to_dict())
    planner.module.save(final, state, planner.config, {"stage": "pretrained",
                                                        **provenance(run, cfg)})  # fmt: skip
    return {"steps": 0, "initialised": str(final)}


def namespaced(prefix: str, info: dict) -> dict:
    """Metric keys under `prefix/` (STYLE.md #12); keys that carry a namespace keep it."""
    return {k if "/" in k else f"{prefix}/{k}": v for k, v in info.items()}
