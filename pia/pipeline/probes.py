"""The probe states of a run (issue 14's diagnostics): where pretraining and finetuning log
whether Q ranks the first action (pia.tdmpc2.probe).

- `rest`: the finetuning environment's standing start (at rest in the grid slot of the
  held-out track, the paper's start), with the finetuning source id;
- `data`: 64 first observations of sequences drawn once from B_offline with a fixed
  generator (the same states at every log line of a run, whatever its seed).
"""

from __future__ import annotations

import numpy as np

from pia.pipeline.buffer import SOURCES, track_vocab
from pia.pipeline.config import RunConfig

DATA_PROBES = 64
DATA_PROBE_SEED = 20261215


def build_probes(cfg: RunConfig, offline_sampler) -> dict[str, tuple[np.ndarray, ...]]:
    """{name: (obs (S, 125), track_id (S,), source_id (S,))} for `probe_metrics`."""
    from pia.env.racing import RacingEnv
    from pia.pipeline.finetune import source_name

    f = cfg.finetune
    env = RacingEnv(track=f.track, dynamics=f.dynamics, surface=f.surface, start="line")
    obs, _ = env.reset(seed=0)
    env.close()
    vocab = track_vocab(cfg)
    one = np.ones(1, np.int32)
    rest = (obs[None], one * vocab.index(f.track), one * SOURCES.index(source_name(cfg)))
    batch = offline_sampler.sample(np.random.default_rng(DATA_PROBE_SEED), DATA_PROBES)
    data = (batch["obs"][:, 0], batch["track_id"], batch["source_id"])
    return {"rest": rest, "data": data}


def probe_log(state, tcfg, probes: dict) -> dict:
    """The probe/ metrics of every probe set for the current agent parameters."""
    from pia.tdmpc2.probe import probe_metrics

    out = {}
    for name, (obs, track_id, source_id) in probes.items():
        out.update(probe_metrics(state.params, tcfg, name, obs, track_id, source_id))
    return out
