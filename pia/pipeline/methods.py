"""The methods of the paper's Table 7 on one pipeline (`cli.py run --method M`, issue 15).

| method | Table 7 row | stage B (offline) | stage C (online, held-out task) |
|---|---|---|---|
| `pia` | PIA-MBRL-ODE | TD-MPC2 on every dataset | finetuning, 50/50 batches |
| `pia-ac` | PIA-MBRL-AC | TD-MPC2 on the target-simulator datasets | the same |
| `fowm` | FOWM | FOWM (pia.fowm) on the target-simulator datasets | the same |
| `iql` | IQL | IQL (pia.iql) on the target-simulator datasets | none: evaluation episodes |
| `sac` | SAC scratch | none | SAC (pia.sac) from scratch |
| `tdmpc2-scratch` | SCRATCH (Table 9) | none: initial agent saved | finetuning, online batches |
| `sac-ode` | SAC + ODE (Table 13) | SAC updates on the ODE datasets | SAC online from it |

Every method uses the experiment's buffer (the same dataset files, selected by source id),
the same held-out task, episode cap and starts (`finetune.episode_seed`). TD-MPC2, FOWM and
IQL share the stage B code, and the two planners (TD-MPC2, FOWM) the stage C code, through
`AgentAdapter`: the agent module (each has `init`, `update`, `save`, `load`; the planners
also `act` and `initial_mean`), its config and the kind of batch it learns from.
Outputs of a method other than `pia` live in RUN/methods/<method>/ (pia.pipeline.rundir).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from pia.pipeline.config import RunConfig
from pia.pipeline.rundir import RunDir

LABELS = {
    "iql": "IQL",
    "sac": "SAC scratch",
    "fowm": "FOWM",
    "pia-ac": "PIA-MBRL-AC",
    "pia": "PIA-MBRL-ODE",
    "tdmpc2-scratch": "TD-MPC2 scratch",
    "sac-ode": "SAC + ODE",
}
"""Row names, in Table 7's order (top to bottom)."""

IQL_NO_FINETUNING = (
    "IQL is evaluated offline, without finetuning (the paper, App. G.2: 'All evaluations "
    "are conducted in the offline setting'): its row comes from evaluation episodes"
)


@dataclass(frozen=True)
class AgentAdapter:
    """What stage B (and, for planners, stage C) calls of an agent."""

    name: str
    """'tdmpc2', 'fowm' or 'iql'."""
    module: ModuleType
    """The agent module: init(key, cfg, obs_dim, act_dim), update(state, cfg, batch),
    save(path, state, cfg, extra), load(path); planners also act and initial_mean."""
    config: object
    """Its config (TDMPC2Config, FOWMConfig, IQLConfig) for this run's one-hot slots."""
    steps: int
    """Offline updates of stage B (N_pre)."""
    batch: str
    """'sequence' (SequenceSampler, horizon H: the planners) or 'transition' (1-step
    TransitionSampler with the agent's gamma: IQL)."""
    probes: bool
    """Whether the pia.tdmpc2 Q-ranking probes apply (TD-MPC2 only)."""


def agent_adapter(cfg: RunConfig) -> AgentAdapter:
    """The agent of `cfg.method` ('pia', 'pia-ac': TD-MPC2; 'fowm': FOWM; 'iql': IQL)."""
    from pia.pipeline.buffer import SOURCES, track_vocab

    slots = {"num_tracks": len(track_vocab(cfg)), "num_sources": len(SOURCES)}
    if cfg.method in ("pia", "pia-ac", "tdmpc2-scratch"):
        from pia.tdmpc2 import agent

        tcfg = cfg.agent.tdmpc2(**slots)
        if cfg.method == "tdmpc2-scratch":  # no offline updates; no offline states to probe
            return AgentAdapter("tdmpc2", agent, tcfg, 0, "sequence", False)
        return AgentAdapter("tdmpc2", agent, tcfg, cfg.pretrain.steps, "sequence", True)
    if cfg.method == "fowm":
        from pia.fowm import agent

        return AgentAdapter("fowm", agent, cfg.fowm.config(**slots), cfg.fowm.steps, "sequence",
                            False)  # fmt: skip
    if cfg.method == "iql":
        from pia.iql import agent

        return AgentAdapter("iql", agent, cfg.iql.config(), cfg.iql.steps, "transition", False)
    raise ValueError(
        f"--method {cfg.method}: SAC has no offline agent of this kind (SAC "
        "scratch has no stage B; SAC + ODE's is pia.pipeline.sac_stage.warm_start)"
    )


def planner_agent(cfg: RunConfig) -> AgentAdapter:
    """`agent_adapter` of a planning method; ValueError naming --method otherwise."""
    if not is_planner(cfg.method):
        raise ValueError(f"--method {cfg.method}: not a planning agent (no finetuning stage)")
    return agent_adapter(cfg)


def is_planner(method: str) -> bool:
    from pia.pipeline.method_config import PLANNERS

    return method in PLANNERS


def stage_b_output(method: str) -> str | None:
    """The checkpoint stage B leaves for stage C (RUN[/methods/M]/checkpoints/NAME), or None
    for SAC scratch, which has no stage B."""
    return {"sac": None, "sac-ode": "warm-start"}.get(method, "pretrained")


def check_reuse(method: str, reuse: str | None) -> None:
    """--reuse-pretrained is for the methods whose stage B is a pretrained checkpoint on
    B_offline; for the others a ValueError naming the flag (never silently ignored)."""
    from pia.pipeline.method_config import ADOPTS_PRETRAINED

    if reuse and method not in ADOPTS_PRETRAINED:
        raise ValueError(
            f"--reuse-pretrained: --method {method} has no pretrained checkpoint to adopt "
            f"(only {', '.join(ADOPTS_PRETRAINED)} pretrain on B_offline)"
        )


def check_keep(method: str, reuse: str | None, keep_every: int) -> None:
    """--keep-every keeps snapshots of this run's own pretraining on B_offline: a
    ValueError naming the flag for the methods without one, or beside --reuse-pretrained
    (an adopted stage B has no snapshots to keep)."""
    from pia.pipeline.method_config import ADOPTS_PRETRAINED
    from pia.pipeline.pretrain import check_keep_every

    check_keep_every(keep_every)
    if keep_every and method not in ADOPTS_PRETRAINED:
        raise ValueError(
            f"--keep-every: --method {method} has no pretraining on B_offline to keep "
            f"snapshots of (only {', '.join(ADOPTS_PRETRAINED)} do)"
        )
    if keep_every and reuse:
        raise ValueError(
            "--keep-every with --reuse-pretrained: an adopted stage B has no snapshots; "
            "drop one of them"
        )


def pretrain_stage(
    run: RunDir, cfg: RunConfig, reuse: str | None = None, keep_every: int = 0
) -> dict:
    """Stage B of `cfg.method` (resumable); SAC scratch has none and says so. `reuse`: a
    run directory whose finished stage B, if its inputs equal this run's, is taken instead
    (pia.pipeline.reuse). `keep_every`: snapshots of the planner's pretraining
    (pia.pipeline.pretrain.pretrain)."""
    run = run.for_method(cfg.method)
    check_reuse(cfg.method, reuse)
    check_keep(cfg.method, reuse, keep_every)
    if cfg.method == "sac":
        return {"skipped": "SAC scratch has no offline phase (Table 7: trained from scratch)"}
    if cfg.method == "tdmpc2-scratch":
        from pia.pipeline.pretrain import initial_checkpoint

        return initial_checkpoint(run, cfg)
    if cfg.method == "sac-ode":
        from pia.pipeline.sac_stage import warm_start

        return warm_start(run, cfg)
    from pia.pipeline.pretrain import pretrain

    if reuse:
        from pia.pipeline.reuse import adopt_pretrained

        if adopt_pretrained(run, cfg, Path(reuse)):
            return {"reused_from": str(Path(reuse).resolve()), "steps": agent_adapter(cfg).steps}
    return pretrain(run, cfg, keep_every)


def finetune_stage(run: RunDir, cfg: RunConfig) -> dict:
    """Stage C of `cfg.method` (resumable): finetuning, IQL's evaluation episodes, or SAC
    from scratch."""
    run = run.for_method(cfg.method)
    if is_planner(cfg.method):
        from pia.pipeline.finetune import finetune

        return finetune(run, cfg)
    if cfg.method == "iql":
        from pia.pipeline.iql_stage import evaluate_offline

        return evaluate_offline(run, cfg)
    from pia.pipeline.sac_stage import train_online

    return train_online(run, cfg)


def needs_buffer(method: str) -> bool:
    """Whether the method reads B_offline (every method but SAC and TD-MPC2 scratch)."""
    from pia.pipeline.method_config import NO_OFFLINE_DATA

    return method not in NO_OFFLINE_DATA


def stage_c_episodes(run: RunDir, method: str) -> list[dict]:
    """The episodes of `method`'s row in the Appendix E table, in order: its online
    episodes, or IQL's evaluation episodes; [] when it has not run here."""
    mrun = run.for_method(method)
    pattern = "eval-*.json" if method == "iql" else "finetune-*.json"
    return [mrun.read_json(p) for p in sorted(mrun.episodes.glob(pattern))]
