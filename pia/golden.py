"""How the learning agents' golden files are written (golden/<agent>/), the same way for
pia.tdmpc2, pia.fowm and pia.iql: the generators in reference/golden_<agent>.py build a seeded
state, fixed inputs and the outputs; `regen_main` writes them.

    golden/<agent>/params.{npz,json}    the state (or parameters), pia.checkpoint format
    golden/<agent>/outputs.npz          inputs as `in/<name>`, outputs under their names
    golden/<agent>/outputs.json         provenance, versions, input names, tolerances
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pia import checkpoint


def flat(tree) -> np.ndarray:
    """Every leaf of a pytree, raveled and concatenated in pytree-leaf order (how the
    goldens store updated parameters)."""
    import jax

    return np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(tree)])


@dataclass(frozen=True)
class AgentGolden:
    """What one generator produced: the state saved as params, its config, the inputs and
    outputs (name -> array), the per-output tolerances and provenance details."""

    state: Any
    config: Any
    inputs: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    tolerances: dict[str, dict]
    seed: int
    obs_dim: int
    act_dim: int
    note: str | None = None


def write_agent_golden(out: Path, generator: str, golden: AgentGolden) -> None:
    """Write golden/<agent>/ (see the module docstring); `generator` is the script's path
    relative to the repository, recorded with the commit."""
    provenance = {
        "generator": generator,
        "commit": checkpoint.git_commit(Path(__file__).parent),
        "seed": golden.seed,
        "config": golden.config.to_dict(),
        "obs_dim": golden.obs_dim,
        "act_dim": golden.act_dim,
    }
    if golden.note:
        provenance["note"] = golden.note
    out.mkdir(parents=True, exist_ok=True)
    checkpoint.save(out / "params", golden.state, provenance)
    arrays = {**{f"in/{k}": v for k, v in golden.inputs.items()}, **golden.outputs}
    np.savez(out / "outputs.npz", **arrays)
    sidecar = {
        **provenance,
        "versions": checkpoint.versions(),
        "inputs": sorted(golden.inputs),
        "tolerances": golden.tolerances,
    }
    (out / "outputs.json").write_text(json.dumps(sidecar, indent=2, sort_keys=True) + "\n")


def regen_main(out: Path, generator: str, doc: str, build: Callable[[], AgentGolden]) -> None:
    """The `--regen` command line of a generator: refuses to overwrite existing goldens
    without the flag, then builds and writes them."""
    ap = argparse.ArgumentParser(description=doc)
    ap.add_argument("--regen", action="store_true", help=f"overwrite {out}")
    args = ap.parse_args()
    if not args.regen and (out / "outputs.npz").exists():
        sys.exit(f"{out} exists; pass --regen to overwrite")
    golden = build()
    write_agent_golden(out, generator, golden)
    print(f"wrote {out}: {', '.join(sorted(golden.outputs))}")
