"""The probe states of a run (issue 14's diagnostics): where pretraining and finetuning log
whether Q ranks the first action (pia.tdmpc2.probe).

- `rest`: the finetuning environment's standing start (at rest in the grid slot of the
  held-out track, the paper's start), with the finetuning source id;
- `data`: 64 first observations of sequences drawn once from B_offline with a fixed
  generator (the same states at every log line of a run, whatever its seed);
- `data` transitions (`probe/data_dyn_*`): the first transitions of 1024 sequences drawn
  the same way (another fixed seed), for the latent model's one-step error; `task`
  (`probe/task_dyn_*`): those of them on the finetuning track, when B_offline has any (the
  held-out track's ODE data for PIA-MBRL-ODE).
Drawing them uses generators of their own: the training batches are the same with or without.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pia.pipeline.config import RunConfig

DATA_PROBES = 64
DATA_PROBE_SEED = 20261215
TRANSITION_PROBES = 1024
TRANSITION_PROBE_SEED = 20261216


def build_probes(cfg: RunConfig, offline_sampler) -> dict[str, tuple[np.ndarray, ...]]:
    """{name: (obs (S, 125), track_id (S,), source_id (S,))} for `probe_metrics`."""
    from pia.env.racing import RacingEnv
    from pia.pipeline.finetune import task_ids

    f = cfg.finetune
    rest_env = dataclasses.replace(cfg.finetune_env(), start="line")  # the paper's start
    env = RacingEnv(track=f.track, dynamics=f.dynamics, config=rest_env)
    obs, _ = env.reset(seed=0)
    env.close()
    track_id, source_id = task_ids(cfg)
    one = np.ones(1, np.int32)
    rest = (obs[None], one * track_id, one * source_id)
    batch = offline_sampler.sample(np.random.default_rng(DATA_PROBE_SEED), DATA_PROBES)
    data = (batch["obs"][:, 0], batch["track_id"], batch["source_id"])
    probes = {"rest": rest, "data": data}
    b = offline_sampler.sample(np.random.default_rng(TRANSITION_PROBE_SEED), TRANSITION_PROBES)
    moves = (b["obs"][:, 0], b["action"][:, 0], b["obs"][:, 1], b["track_id"], b["source_id"])
    probes["data_dyn"] = moves
    on_task = b["track_id"] == track_id
    if on_task.any():
        probes["task_dyn"] = tuple(x[on_task] for x in moves)
    return probes


def probe_log(state, tcfg, probes: dict) -> dict:
    """The probe/ metrics of every probe set for the current agent parameters (Q and prior
    for state sets, the latent model's one-step error for the `*_dyn` transition sets)."""
    from pia.tdmpc2.probe import dynamics_metrics, probe_metrics

    out = {}
    for name, arrays in probes.items():
        if name.endswith("_dyn"):
            out.update(dynamics_metrics(state.params, tcfg, name.removesuffix("_dyn"), *arrays))
        else:
            out.update(probe_metrics(state.params, tcfg, name, *arrays))
    return out
