"""The comparison methods of the paper's Table 7 as config sections of a run (issue 15).

`RunConfig.method` picks one of `METHODS`; each baseline has its own frozen section here,
validated like every other (`param` rules, `--fowm.FIELD`, `--iql.FIELD`, `--sac.FIELD`),
with the paper's table value in each field's docstring. The run presets (pia.pipeline.
config) scale them; where a preset departs from the table it says so and why.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pia.pipeline.checks import flag, param, validate

METHODS = ("pia", "pia-ac", "fowm", "iql", "sac", "tdmpc2-scratch", "sac-ode")
"""Table 7's rows: PIA-MBRL-ODE ('pia'), PIA-MBRL-AC ('pia-ac'), FOWM, IQL, SAC scratch; Table
9's SCRATCH, TD-MPC2 trained entirely online ('tdmpc2-scratch', Section 4.2); and Table 13's
SAC + ODE, SAC warm-started offline on the ODE datasets, then online SAC ('sac-ode', F.8)."""

ODE_ONLY = ("sac-ode",)
"""Methods whose offline phase reads the ODE datasets of B_offline alone."""

NO_OFFLINE_DATA = ("sac", "tdmpc2-scratch")
"""Methods that read no offline data: B_offline is neither built nor opened for them."""

PLANNERS = ("pia", "pia-ac", "fowm", "tdmpc2-scratch")
"""Methods whose stage C is the planners' finetuning (TD-MPC2 or FOWM with MPPI)."""

ADOPTS_PRETRAINED = ("pia", "pia-ac", "fowm", "iql")
"""Methods whose stage B is a pretrained checkpoint on B_offline: one run may adopt another's
(`--reuse-pretrained`), and an experiment shares it between the tasks it serves."""

TARGET_ONLY = ("pia-ac", "fowm", "iql")
"""Methods trained on the target-simulator (the paper's AC) datasets alone: ODE datasets of
B_offline are left out ("uses AC datasets")."""


def _fowm_presets() -> list[str]:
    from pia.fowm.config import PRESETS

    return sorted(PRESETS)


def _iql_presets() -> list[str]:
    from pia.iql.config import PRESETS

    return sorted(PRESETS)


SAC_PRESETS = ("paper", "smoke", "tiny")
"""pia.sac.config presets: PAPER (Table 15), SMOKE (32 x 2), TINY (16)."""


@dataclass(frozen=True)
class FOWMMethodConfig:
    """`--method fowm`: TD-MPC v1 FOWM (pia.fowm, Table 17), offline then online like stage C."""

    preset: str = param("paper", choices=_fowm_presets)
    """pia.fowm preset the other fields are copied onto: 'paper' / 'default' (Table 17's
    5 Qs, H 5), 'tiny' (tests: 3 Qs, H 3, 2 iterations)."""
    mlp_dim: int = param(512, lo=1)
    """Hidden width of dynamics, reward, policy, Q and V (Table 17: 512)."""
    enc_dim: int = param(256, lo=1)
    """Hidden width of the encoder (official code: 256)."""
    latent_dim: int = param(50, lo=1)
    """Latent size (Table 17: 50)."""
    batch_size: int = param(1024, lo=1)
    """Sequences per update (Table 17: 1024)."""
    num_samples: int = param(512, lo=1)
    """MPPI Gaussian samples; policy trajectories add 10 % (Table 17: 512)."""
    num_elites: int = param(50, lo=1)
    """Elites (Table 17: 50)."""
    iterations: int = param(1, lo=1)
    """MPPI iterations (Table 17: 1)."""
    discount: float = param(0.992, lo=0, lo_open=True, hi=1, hi_open=True)
    """gamma (Table 17: 0.992)."""
    uncertainty_coef: float = param(1.0, lo=0)
    """lambda, the Q-ensemble-std penalty of the planner (Table 17: 1)."""
    task_conditioning: str = param("none", choices=("all", "none"))
    """'none': FOWM as published; 'all': PIA's one-hot track and source ids (Sec. 3.4)."""
    steps: int = param(1_000_000, lo=1)
    """Offline updates on the target-simulator datasets before finetuning (the same budget
    as PIA's N_pre in each preset; Table 17 gives none)."""

    def __post_init__(self) -> None:
        validate(self, "fowm")
        self.config(num_tracks=1, num_sources=2)

    def config(self, num_tracks: int, num_sources: int):
        """The FOWMConfig: the preset with every field of this class but `preset` and
        `steps` copied onto the field of the same name, plus the one-hot slots."""
        from pia.fowm.config import preset

        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del changes["preset"], changes["steps"]
        try:
            return preset(self.preset, **changes, num_tracks=num_tracks, num_sources=num_sources)
        except (TypeError, ValueError) as err:
            given = ", ".join(f"{flag('fowm', k)} {v!r}" for k, v in sorted(changes.items()))
            raise ValueError(
                f"--fowm.preset {self.preset!r} with {given}: the FOWM config refuses this "
                f"combination ({err})"
            ) from None


@dataclass(frozen=True)
class IQLMethodConfig:
    """`--method iql`: offline IQL (pia.iql, Table 16), evaluated without finetuning."""

    preset: str = param("paper", choices=_iql_presets)
    """pia.iql preset: 'paper' / 'default' (Table 16 networks, 3 x 256), 'tiny' (tests)."""
    batch_size: int = param(256, lo=1)
    """Transitions per update (Table 16: 256)."""
    gamma: float = param(0.992, lo=0, lo_open=True, hi=1, hi_open=True)
    """Discount (Table 16: 0.992)."""
    expectile: float = param(0.6, lo=0, lo_open=True, hi=1, hi_open=True)
    """Expectile tau of the V regression (Table 16: 0.6)."""
    temperature: float = param(1.0, lo=0)
    """AWR inverse temperature beta (Table 16: 1)."""
    steps: int = param(3_000_000, lo=1)
    """Offline updates, also the actor's cosine-lr horizon (Table 16: 3e6)."""

    def __post_init__(self) -> None:
        validate(self, "iql")
        self.config()

    def config(self):
        """The IQLConfig: the preset with these fields (`steps` as `num_updates`)."""
        from pia.iql.config import preset

        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del changes["preset"]
        changes["num_updates"] = changes.pop("steps")
        return preset(self.preset, **changes)


@dataclass(frozen=True)
class SACMethodConfig:
    """`--method sac`: SAC from scratch online on the held-out task (pia.sac, Table 15), for
    `finetune.episodes` episodes of at most `finetune.max_episode_steps` steps."""

    preset: str = param("paper", choices=SAC_PRESETS)
    """pia.sac preset: 'paper' (Table 15), 'smoke' (hidden 32 x 2), 'tiny' (hidden 16)."""
    batch_size: int = param(128, lo=1)
    """Transitions per update (Table 15: 128)."""
    start_steps: int = param(2000, lo=0)
    """Uniformly random actions before the policy acts and updates start (Table 15: 2000)."""
    utd_ratio: float = param(1.0, lo=0)
    """Updates per collected transition, during the episode as pia.sac trains (Table 15:
    update interval 1)."""
    warm_start_steps: int = param(50_000, lo=1)
    """`--method sac-ode` only: SAC updates on the ODE datasets before online SAC (F.8:
    "50,000 steps gradient updates on ODE data")."""

    def __post_init__(self) -> None:
        validate(self, "sac")

    def config(self):
        """The SACConfig: the preset with `batch_size` and `start_steps`."""
        from pia.sac import config as sac_config

        base = {"paper": sac_config.PAPER, "smoke": sac_config.SMOKE, "tiny": sac_config.TINY}
        return dataclasses.replace(
            base[self.preset], batch_size=self.batch_size, start_steps=self.start_steps
        )
