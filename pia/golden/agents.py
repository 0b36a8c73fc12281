"""How the learning agents' golden files are made, the same way for tdmpc2, fowm, iql
and sac (pia.golden.<agent>):

    golden/<agent>/params.npz    the seeded state (or world-model parameters), one array per
                                 pytree leaf under pia.checkpoint's key names, so
                                 `pia.checkpoint.load(path, template)` reads it
    golden/<agent>/outputs.npz   inputs as `in/<name>` (every random number among them, as
                                 arrays: a port needs no PRNG), outputs under their names

Each agent module defines `CONFIG` (its config class), `golden_config()`,
`golden_state(cfg)`, `golden_inputs(cfg)`, `compute_outputs(state, cfg, inputs)` (what the
test recomputes from the stored state and inputs), `SEED`, `OBS_DIM`, `ACT_DIM`,
`TOLERANCES`, and `build()`, which is `agent_files(<agent>, what, note)`.
"""

from __future__ import annotations

import importlib
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pia.golden.compare import tolerance
from pia.golden.files import GOLDEN_DIR, GoldenFile, read_arrays

PARAMS_TOLERANCE = tolerance(
    2e-5,
    0.0,
    "weight",
    "float32 initialisation from the same PRNG key: the random bits are the same everywhere, "
    "their transformation is not: FOWM's and IQL's orthogonal initialisation (a QR "
    "factorisation) gave weights up to 2.2e-6 apart on two x86 CPUs (Intel Xeon, where the "
    "files were written, and AMD EPYC, 2026-12-22); ~10x that",
)
"""Of a fresh `golden_state` against params.npz (every array)."""


def transition_inputs(
    seed: int, batch: int, obs_dim: int, act_dim: int, discount: float
) -> dict[str, np.ndarray]:
    """The inputs the transition agents' goldens share (iql, sac), drawn in this order from
    `np.random.default_rng(seed)`: obs, action, N(0, 1) policy noise `eps`, and a batch of
    rewards, next observations and discounts (`discount`, 0 where ~30 % terminate)."""
    rng = np.random.default_rng(seed)
    term = rng.random(batch) < 0.3
    return {
        "obs": rng.normal(size=(batch, obs_dim)).astype(np.float32),
        "action": rng.uniform(-1, 1, (batch, act_dim)).astype(np.float32),
        "eps": rng.normal(size=(batch, act_dim)).astype(np.float32),
        "batch_reward": rng.normal(size=batch).astype(np.float32),
        "batch_next_obs": rng.normal(size=(batch, obs_dim)).astype(np.float32),
        "batch_discount": np.where(term, 0.0, discount).astype(np.float32),
    }


def flat(tree) -> np.ndarray:
    """Every leaf of a pytree, raveled and concatenated in pytree-leaf order (how the
    goldens store updated parameters)."""
    import jax

    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(tree)])


def checkpoint_arrays(state) -> dict[str, np.ndarray]:
    """The arrays `pia.checkpoint.save` writes for `state`, by key (written through a
    temporary checkpoint, so the key names are exactly the ones `checkpoint.load` reads)."""
    from pia import checkpoint

    with tempfile.TemporaryDirectory() as tmp:
        checkpoint.save(Path(tmp) / "params", state, {})
        return read_arrays(Path(tmp) / "params.npz")


def load_state(agent: str, template, golden_dir: Path = GOLDEN_DIR):
    """golden/<agent>/params.npz read into the structure of `template`."""
    from pia import checkpoint

    return checkpoint.load(golden_dir / agent / "params", template)


@dataclass(frozen=True)
class AgentGolden:
    """What one agent generator produced: the state saved as params, its config, the inputs
    and outputs (name -> array), the per-output tolerances and provenance details."""

    state: Any
    config: Any
    inputs: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    tolerances: dict[str, dict]
    seed: int
    obs_dim: int
    act_dim: int
    what: str
    """One sentence: what the outputs are (the sidecars' description)."""
    note: str | None = None


def files(agent: str, g: AgentGolden) -> list[GoldenFile]:
    """params and outputs of golden/<agent>/ (see the module docstring)."""
    case = {
        "seed": g.seed,
        "config": g.config.to_dict(),
        "obs_dim": g.obs_dim,
        "act_dim": g.act_dim,
        "params_file": f"{agent}/params.npz",
    }
    if g.note:
        case["note"] = g.note
    params = checkpoint_arrays(g.state)
    return [
        GoldenFile(
            path=f"{agent}/params",
            description=(
                f"the seeded {agent} state of the golden outputs, one array per pytree leaf "
                "(pia.checkpoint key names: checkpoint.load(path, template) reads it): load "
                "it as the weights of a port"
            ),
            arrays=params,
            inputs=tuple(params),
            tolerances={"*": PARAMS_TOLERANCE},
            case=case,
            array_info={k: {"unit": "weight (or optimiser state / counter)"} for k in params},
            compressed=False,
        ),
        GoldenFile(
            path=f"{agent}/outputs",
            description=(
                f"{g.what} Inputs are `in/<name>`; feed them and params.npz through the "
                "port and compare the outputs"
            ),
            arrays={**{f"in/{k}": v for k, v in g.inputs.items()}, **g.outputs},
            inputs=tuple(f"in/{k}" for k in g.inputs),
            tolerances=g.tolerances,
            case=case,
            array_info={k: {"unit": t["unit"]} for k, t in g.tolerances.items()},
            compressed=False,
        ),
    ]


def tol(atol: float, unit: str, reason: str) -> dict:
    """An absolute tolerance entry (float32 network outputs: rtol 0)."""
    return tolerance(atol, 0.0, unit, reason)


def agent_files(agent: str, what: str, note: str | None = None) -> list[GoldenFile]:
    """The files of golden/<agent>/ from the protocol of module pia.golden.<agent> (the
    module docstring): its seeded state, inputs and recomputed outputs."""
    m = importlib.import_module(f"pia.golden.{agent}")
    cfg = m.golden_config()
    state = m.golden_state(cfg)
    inputs = m.golden_inputs(cfg)
    golden = AgentGolden(
        state=state,
        config=cfg,
        inputs=inputs,
        outputs=m.compute_outputs(state, cfg, inputs),
        tolerances=m.TOLERANCES,
        seed=m.SEED,
        obs_dim=m.OBS_DIM,
        act_dim=m.ACT_DIM,
        what=what,
        note=note,
    )
    return files(agent, golden)
