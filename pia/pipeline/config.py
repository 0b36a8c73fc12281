"""Configuration of the PIA-MBRL pipeline (Algorithm 1), as frozen dataclasses and presets.

One `RunConfig` describes a whole experiment: which datasets build the offline buffer (A),
how long to pretrain (B), and where to finetune (C). Presets are named instances, not code
paths: `smoke` (CI, minutes), `default` (the README's first command, ~31 min on 2 cores), `mini`
(a small but meaningful experiment, ~80-90 core-minutes), `paper` (the paper's sizes, for a
GPU) and `ode` (the TD-MPC2 check on the ODE alone). `method` picks the row of Table 7 to
run; the baselines' sections (`fowm`, `iql`, `sac`) live in pia.pipeline.method_config.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pia.env.actions import ActionConfig
from pia.env.config import EnvConfig
from pia.pipeline.checks import flag, param, validate
from pia.pipeline.method_config import (
    METHODS,
    ODE_ONLY,
    PLANNERS,
    TARGET_ONLY,
    FOWMMethodConfig,
    IQLMethodConfig,
    SACMethodConfig,
)

MAX_SEED = 1_000_000
"""Largest --seed: derived seeds (seed * 1000 + 100 * dataset, for SAC's JAX keys) must stay
below 2**32, where JAX keys wrap around silently and two seeds would share their streams."""


def _agent_presets() -> list[str]:
    from pia.tdmpc2.config import PRESETS

    return sorted(PRESETS)


def _uncertainty_forms() -> tuple[str, ...]:
    from pia.tdmpc2.config import UNCERTAINTY_FORMS

    return UNCERTAINTY_FORMS


def _entropy_forms() -> tuple[str, ...]:
    from pia.tdmpc2.config import ENTROPY_FORMS

    return ENTROPY_FORMS


def _task_conditioning() -> tuple[str, ...]:
    from pia.tdmpc2.config import TASK_CONDITIONING

    return TASK_CONDITIONING


def _surfaces() -> list[str]:
    from pia.params import SURFACE_GRIP

    return sorted(SURFACE_GRIP)


def _dynamics_names() -> list[str]:
    from pia.dynamics.registry import dynamics_names

    return dynamics_names()


def _start_modes() -> tuple[str, ...]:
    from pia.env.config import START_MODES

    return START_MODES


@dataclass(frozen=True)
class BufferConfig:
    """Stage A: which datasets to generate and merge into B_offline."""

    sim_tracks: tuple[str, ...] = param((), nonempty=True, unique=True)
    """Tracks with target-simulator datasets (the paper's AC datasets, e.g. its 6T split)."""
    ode_tracks: tuple[str, ...] = param((), nonempty=True, unique=True)
    """Tracks with ODE datasets (PIA-MBRL-ODE adds ODE data of the held-out tracks, Sec. 4.2)."""
    ode_dynamics: str = param("ode", choices=("ode", "ode_simplified"))
    """Dynamics of the synthetic datasets: 'ode' or 'ode_simplified' (Appendix F.9)."""
    ode_params: str = param("")
    """Car parameters of the synthetic datasets: a parameter file written by `cli.py sysid
    fit` (e.g. reference/sysid_f3_identified.json), or '' for the nominal F3 car of Appendix
    C. Relative paths are relative to the working directory; the dataset manifests record the
    parameters' digest."""
    ode_grip_range: tuple[float, float] = param((1.0, 1.0), lo=0.5, hi=1.2)
    """Grip-parameterised ODE family: each episode of the ODE datasets (never the target
    simulator's) drives on a grip scale drawn uniformly in [lo, hi], times the surface grip,
    and its dataset records the scale per episode; the observation does not show it (the
    agent must infer the grip, as in AC). (1, 1): the nominal car. E.g. 0.8 1.05 covers
    Appendix B.2's dusty 0.86 and green 0.94 (reference/sysid.md). Bounded to [0.5, 1.2]:
    well beyond any AC surface either way, while the Table 4 tyre model (fitted at nominal
    grip) is not extrapolated to ice or to a grip no surface has."""
    ode_signal: str = param("all", choices=("all", "geometry", "dynamics"))
    """What the agent sees of the ODE samples of B_offline (pretraining and the offline half
    of finetuning batches; target-simulator samples are never masked), Appendix F.4's ODE
    signal ablation: 'all' (ODE G+D, PIA-MBRL-ODE), 'geometry' (ODE G only: the dynamics
    channels zeroed) or 'dynamics' (ODE D only: the geometry channels zeroed), by the groups
    of pia.env.observation.LAYOUT (geometry: gap, rays, out-of-track flag, curvature)."""
    generator: str = param("driver", choices=("driver", "sac", "sac+driver"))
    """'driver': the reference driver with exploration noise (fast, documented alternative);
    'sac': SAC trained per track and dataset (the paper's generator, Section 4.1);
    'sac+driver': both, two datasets per track (RUN/datasets/<source>-<track> and
    <source>-<track>-driver): SAC's many failed and recovered starts beside the driver's good
    ones (reference/pipeline.md, "The standing start")."""
    episodes: int = param(4, lo=1)
    """Episodes per dataset of the driver (generators 'driver', 'sac+driver')."""
    num_envs: int = param(4, lo=1)
    """Cars driven in parallel per dataset."""
    max_episode_steps: int = param(1500, lo=1)
    """Episode cap while generating data, steps at 25 Hz."""
    driver_noise: float = param(0.3, lo=0)
    """Std of the Gaussian noise added to the reference driver's actions (action units)."""
    driver_lookahead_floor_m: float = param(0.0, lo=0)
    """The reference driver's shortest pure-pursuit look-ahead, m (DriverConfig.
    lookahead_floor_m; 0, the default, as before it existed). 15 m makes the driver merge
    from a grid slot instead of winding to full lock at rest; on `mini` it halved how often
    the agent reaches lock at the start but did not make the start safer (3 seeds,
    reference/pipeline.md "The start lock"), so no preset sets it."""
    random_action_prob: float = param(0.2, lo=0, hi=1)
    """Per-step probability that a car's action is replaced by a uniformly random one (one
    step, which the driver then corrects): every state sees large actions too, as SAC's
    exploration provides in the paper's data; the planner samples such actions."""
    burst_prob: float = param(0.001, lo=0, hi=1)
    """Per-step probability that a car starts a burst of uniformly random actions: the data
    then holds large actions, recoveries and crashes, not only a good driver's narrow band."""
    burst_steps: int = param(6, lo=1)
    """Length of a random-action burst, steps (0.24 s at 25 Hz)."""
    line_start_fraction: float = param(0.5, lo=0, hi=1)
    """Share of episodes started at rest on the start line (as finetuning starts); the rest
    start at random points of the lap at a feasible speed, for coverage of the whole lap.
    Generator 'sac': the probability of a line start per reset (env start 'mixed')."""
    sac_steps: int = param(20000, lo=1)
    """Environment steps of SAC per dataset (generators 'sac', 'sac+driver')."""
    sim_fraction: float = param(1.0, lo=0, lo_open=True, hi=1)
    """Fraction of each simulator dataset's episodes used in the buffer (Appendix F.7)."""
    ode_fraction: float = param(1.0, lo=0, lo_open=True, hi=1)
    """Fraction of each ODE dataset's episodes used in the buffer (Appendix F.7 sweeps it)."""
    datasets: tuple[str, ...] = param((), unique=True)
    """Existing pia.store datasets merged into B_offline as they are (not generated), each
    "PATH" or "PATH:FRACTION" (fraction of its episodes in (0, 1], default 1; a PATH that
    contains ':' needs the fraction, since the last ':' separates it). Relative paths are
    relative to the working directory of each command. E.g. recorded Assetto Corsa data, a
    `cli.py sac` dataset, or RUN/datasets/... of an earlier run. Each must have the ACGym
    layout and action semantics and a source id in ('ode', 'target'); its track id (any name)
    gets a one-hot slot."""

    def __post_init__(self) -> None:
        validate(self, "buffer")
        for entry in self.datasets:
            parse_dataset(entry)
        lo, hi = self.ode_grip_range
        if lo > hi:
            raise ValueError(
                f"{flag('buffer', 'ode_grip_range')} {lo:g} {hi:g}: must be LO HI with LO <= HI"
            )
        if self.ode_params:
            from pia.sysid.params_file import load_car_params

            try:
                load_car_params(Path(self.ode_params).expanduser())
            except (OSError, ValueError, KeyError, TypeError) as err:
                raise ValueError(
                    f"{flag('buffer', 'ode_params')} {self.ode_params!r}: not a readable "
                    f"parameter file of `cli.py sysid fit` ({err})"
                ) from None
        if "driver" in self.generator:
            for name in ("sim_fraction", "ode_fraction"):
                if round(getattr(self, name) * self.episodes) < 1:
                    raise ValueError(
                        f"{flag('buffer', name)} {getattr(self, name)!r} of "
                        f"--buffer.episodes {self.episodes} keeps no episode: raise either"
                    )


def parse_dataset(entry: str) -> tuple[str, float]:
    """(path, fraction) of a `buffer.datasets` entry "PATH" or "PATH:FRACTION"; ValueError
    naming the entry and the expected form."""
    if not isinstance(entry, str) or not entry:
        raise ValueError(f"--buffer.datasets entry {entry!r}: expected 'PATH' or 'PATH:FRACTION'")
    path, sep, tail = entry.rpartition(":")
    if not sep:
        return entry, 1.0
    try:
        fraction = float(tail)
    except ValueError:
        raise ValueError(
            f"--buffer.datasets entry {entry!r}: {tail!r} after the last ':' is not a fraction; "
            f"write 'PATH:FRACTION' (a path containing ':' needs one, e.g. '{entry}:1')"
        ) from None
    if not path:
        raise ValueError(f"--buffer.datasets entry {entry!r}: empty path before ':{tail}'")
    if not (math.isfinite(fraction) and 0.0 < fraction <= 1.0):
        raise ValueError(
            f"--buffer.datasets entry {entry!r}: fraction must be in (0, 1], got {tail!r} "
            "(drop the entry for 0)"
        )
    return path, fraction


@dataclass(frozen=True)
class AgentConfig:
    """The TD-MPC2 agent: a preset of pia.tdmpc2 plus the paper's switches (Section 3.4)."""

    preset: str = param("small", choices=_agent_presets)
    """pia.tdmpc2 preset: 'tiny' (tests), 'cpu' (learning on 2 CPU cores), 'small' (~1M
    parameters) or 'paper' (~5M, Table 18)."""
    uncertainty: str = param("tdmpc2", choices=_uncertainty_forms)
    """Planner regularisation: 'tdmpc2', 'fowm' or 'none' (ablation, Appendix F.4)."""
    task_conditioning: str = param("all", choices=_task_conditioning)
    """'all': one-hot track and source ids on every input; 'none' (ablation, Appendix F.4)."""
    batch_size: int = param(256, lo=1)
    """Sequences per update (Table 18 uses 1024; smaller presets use less)."""
    num_samples: int = param(512, lo=1)
    """MPPI population (Table 18: 512)."""
    iterations: int = param(6, lo=1)
    """MPPI iterations (Table 18: 6)."""
    discount: float = param(0.992, lo=0, lo_open=True, hi=1, hi_open=True)
    """gamma (Table 18: 0.992 for 15k-step episodes). CPU presets with few updates use less,
    so that values propagate within their budget (about 1 / (1 - gamma) steps ahead)."""
    num_elites: int = param(0, lo=0)
    """MPPI elites; 0: Table 18's proportion of the population, num_samples * 64 / 512."""
    num_pi_trajs: int = param(-1, lo=-1)
    """Policy-prior trajectories in the population; -1: Table 18's proportion,
    num_samples * 24 / 512 (0 is allowed: no prior trajectories)."""
    episodic: bool = param(True)
    """Termination head (official TD-MPC2's episodic mode): predicts crashes and low-speed
    stops, so the planner sees a predicted termination; false is the ablation."""
    termination_detach: bool = param(False)
    """Train the termination head on stop-gradient latents, so its BCE shapes no latent
    (issue 14's test of how the head acts; [T]: false)."""
    entropy_form: str = param("squashed", choices=_entropy_forms)
    """Policy entropy: 'squashed' (tanh-corrected, tdmpc2-jax, the paper's base) or
    'gaussian' (current official TD-MPC2; its prior saturates, reference/tdmpc2.md)."""

    bc_coef: float = param(0.0, lo=0)
    """Behaviour-cloning weight on the policy prior (TD3+BC's term; 0 = TD-MPC2 as published,
    reference/tdmpc2.md "Behaviour cloning")."""
    max_std: float = param(2.0, lo=0, lo_open=True)
    """Initial and largest MPPI sampling std (Table 18: 2); a small one with `prior_mean`
    keeps the search near the policy prior."""
    prior_mean: bool = param(False)
    """Start every MPPI plan from the policy prior's trajectory instead of the last plan's
    mean (false: TD-MPC2 as published; reference/tdmpc2.md "Planning near the prior")."""

    # The rest of TDMPC2Config (pia/tdmpc2/config.py, Table 18): None, the default, keeps the
    # preset's value; a value given wins. Each is `--agent.NAME`.
    enc_dim: int | None = param(None, lo=1)
    """Encoder hidden width."""
    mlp_dim: int | None = param(None, lo=1)
    """Hidden width of the dynamics, reward, Q and policy MLPs."""
    latent_dim: int | None = param(None, lo=1)
    """Latent size; a multiple of `simnorm_dim`."""
    num_enc_layers: int | None = param(None, lo=1)
    """Encoder depth (hidden layers + the latent layer)."""
    num_q: int | None = param(None, lo=2)
    """Q-functions in the ensemble (Table 18: 5)."""
    dropout: float | None = param(None, lo=0, hi=1, hi_open=True)
    """Dropout of each Q-function's first hidden layer."""
    simnorm_dim: int | None = param(None, lo=1)
    """SimNorm group size V."""
    num_bins: int | None = param(None, lo=2)
    """Bins of the two-hot reward and value regression."""
    vmin: float | None = param(None)
    """Lowest bin centre, symlog units."""
    vmax: float | None = param(None)
    """Highest bin centre, symlog units."""
    log_std_min: float | None = param(None)
    """Lower bound of the policy prior's log-std."""
    log_std_max: float | None = param(None)
    """Upper bound of the policy prior's log-std."""
    horizon: int | None = param(None, lo=1)
    """Planning horizon H, also the training sequence length."""
    min_std: float | None = param(None, lo=0, lo_open=True)
    """Lower clamp of the MPPI sampling std."""
    temperature: float | None = param(None, lo=0, lo_open=True)
    """MPPI temperature."""
    uncertainty_coef: float | None = param(None, lo=0)
    """Coefficient of the planning uncertainty penalty."""
    lr: float | None = param(None, lo=0, lo_open=True)
    """Adam learning rate of the world model and the prior."""
    enc_lr: float | None = param(None, lo=0, lo_open=True)
    """Adam learning rate of the encoder."""
    grad_clip_norm: float | None = param(None, lo=0, lo_open=True)
    """Global gradient-norm clip."""
    consistency_coef: float | None = param(None, lo=0)
    """Weight of the latent consistency loss."""
    reward_coef: float | None = param(None, lo=0)
    """Weight of the reward cross-entropy."""
    value_coef: float | None = param(None, lo=0)
    """Weight of the Q cross-entropy."""
    rho: float | None = param(None, lo=0, lo_open=True, hi=1)
    """Temporal weight of the sequence losses."""
    entropy_coef: float | None = param(None, lo=0)
    """Policy prior entropy coefficient."""
    termination_coef: float | None = param(None, lo=0)
    """Weight of the termination BCE."""
    tau: float | None = param(None, lo=0, lo_open=True, hi=1)
    """Polyak rate of the target Q-functions."""
    scale_tau: float | None = param(None, lo=0, lo_open=True, hi=1)
    """Rate of the running value-scale estimate."""

    def __post_init__(self) -> None:
        validate(self, "agent")
        self.tdmpc2(num_tracks=1, num_sources=2)  # the combination must be valid too

    def tdmpc2(self, num_tracks: int, num_sources: int):
        """The TDMPC2Config: the preset with every other field of this class copied onto the
        field of the same name (a field added here reaches the agent without more code), the
        elite and policy-trajectory counts in Table 18's proportions of the population unless
        given, and the one-hot slots.
        ValueError naming the --agent flags when the combination is refused."""
        from pia.tdmpc2.config import preset

        base = preset(self.preset)
        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del changes["preset"]
        changes = {k: v for k, v in changes.items() if v is not None}  # None: the preset's
        n = self.num_samples
        if self.num_elites == 0:  # the preset's own counts never leak into another population
            changes["num_elites"] = max(1, round(n * 64 / 512))
        if self.num_pi_trajs < 0:
            changes["num_pi_trajs"] = min(round(n * 24 / 512), n - 1)
        try:
            return base.replace(**changes, num_tracks=num_tracks, num_sources=num_sources)
        except (TypeError, ValueError) as err:
            given = ", ".join(f"{flag('agent', k)} {v!r}" for k, v in sorted(changes.items()))
            raise ValueError(
                f"--agent.preset {self.preset!r} with {given}: the TD-MPC2 config refuses "
                f"this combination ({err})"
            ) from None


PRESET_FIELDS = tuple(
    f.name for f in dataclasses.fields(AgentConfig) if str(f.type).endswith(" | None")
)
"""AgentConfig's fields that default to None, "the preset's value"."""


@dataclass(frozen=True)
class PretrainConfig:
    """Stage B: offline TD-MPC2 on B_offline."""

    steps: int = param(2000, lo=1)
    """Gradient updates N_pre."""
    checkpoint_every: int = param(500, lo=1)
    """Updates between checkpoints (resume point)."""
    log_every: int = param(100, lo=1)
    """Updates between metric lines."""

    def __post_init__(self) -> None:
        validate(self, "pretrain")


@dataclass(frozen=True)
class FinetuneConfig:
    """Stage C: online finetuning on a held-out track and surface in the target simulator."""

    track: str = param("")
    """Held-out track: a built-in track name, a TUMFTM stem or a track CSV (pia.track). The
    presets set it; a command refuses an empty or unknown one before any work."""
    surface: str = param("optimal", choices=_surfaces)
    """'optimal', 'green' or 'dusty' (Appendix B.2)."""
    dynamics: str = param("target", choices=_dynamics_names)
    """Environment E of Algorithm 1: the target simulator (Assetto Corsa's role)."""
    episodes: int = param(10, lo=1)
    """Online episodes N_ep."""
    max_episode_steps: int = param(3000, lo=1)
    """Episode cap, steps at 25 Hz (the paper: 15,000); long enough for a lap (a success)."""
    updates_per_step: float = param(1.0, lo=0)
    """Updates after each episode per collected step (UTD 1, train-after-collect, Sec. 3.4);
    0 collects without updating (an ablation)."""
    online_fraction: float = param(0.5, lo=0, lo_open=True, hi=1, hi_open=True)
    """Share of each batch from B_online, in (0, 1) (Algorithm 1 lines 21-23: 50/50)."""
    online_ramp_steps: int = param(0, lo=0)
    """0: every batch takes `online_fraction` from B_online (Algorithm 1). R > 0: the share
    grows with B_online, online_fraction * n / (n + R) for n online transitions, so the
    first episode's updates take a small share from a buffer of one episode and the share
    reaches half of online_fraction at R transitions (beyond the paper, issue 14:
    `online_share`)."""
    lr_scale: float = param(1.0, lo=0, lo_open=True, hi=1)
    """Learning rates of the finetuning updates as a share of the agent's (its `lr` and the
    world model's encoder lr), in (0, 1]: 1 is Algorithm 1 (the pretraining rates go on);
    smaller steps keep the critic of a pretrained agent from swinging on the first few
    hundred online transitions (issue 14, reference/pipeline.md). Planning and the saved
    agent config are unchanged."""
    eval_episodes: int = param(1, lo=1)
    """Episodes of `cli.py eval` (planner without exploration noise)."""
    actor: str = param("planner", choices=("planner", "prior"))
    """What drives the finetuning and evaluation episodes: 'planner' (MPPI, the paper) or
    'prior' (the policy prior alone, official TD-MPC2's `mpc=false`; sampled while
    finetuning, its mean in evaluation). The updates are the same either way."""
    start: str = param("line", choices=_start_modes)
    """Where episodes start: 'line' (at rest on the start line, every episode: the paper's
    setting), 'mixed' (half of them at a random point of the lap at speed) or 'random'.
    Rolling starts give more driving per episode (checks of the agent's driving at small
    budgets); eval and the report's baseline rows use the same start."""

    def __post_init__(self) -> None:
        validate(self, "finetune")


@dataclass(frozen=True)
class RunConfig:
    """A whole PIA-MBRL experiment."""

    name: str = param("default", nonempty=True)
    """Preset or experiment name (recorded in the run directory)."""
    seed: int = param(0, lo=0, hi=MAX_SEED)
    """Seed of every random stream (generation, sampling, agent, environment), 0..MAX_SEED."""
    method: str = param("pia", choices=METHODS)
    """Table 7's row to run: 'pia' (PIA-MBRL-ODE), 'pia-ac' (PIA-MBRL-AC: without ODE
    datasets), 'fowm', 'iql' (offline only), 'sac' (from scratch, online),
    'tdmpc2-scratch' (Table 9's SCRATCH: TD-MPC2 online only) or 'sac-ode' (Table 13's SAC +
    ODE: SAC warm-started on the ODE datasets, then online); reference/pipeline.md,
    Methods. One run directory holds every method of one experiment."""
    buffer: BufferConfig = field(default_factory=BufferConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    """The racing environment's rules, the same in every stage (pia.env.config.EnvConfig:
    reward, termination, car width, rolling-start speeds, the green surface's gain). Where
    and how long each stage drives is the stage's own (STAGE_ENV_FIELDS): `finetune_env()`
    and `data_env()` are the environments the stages build."""
    fowm: FOWMMethodConfig = field(default_factory=FOWMMethodConfig)
    iql: IQLMethodConfig = field(default_factory=IQLMethodConfig)
    sac: SACMethodConfig = field(default_factory=SACMethodConfig)

    def __post_init__(self) -> None:
        validate(self, "")
        horizon = self.agent.tdmpc2(num_tracks=1, num_sources=2).horizon
        where = f"--agent.preset {self.agent.preset!r}"
        if self.method == "fowm":
            horizon = self.fowm.config(num_tracks=1, num_sources=2).horizon
            where = f"--fowm.preset {self.fowm.preset!r}"
        for section in ("buffer", "finetune"):
            steps = getattr(self, section).max_episode_steps
            if steps < horizon and self.method in PLANNERS:
                raise ValueError(
                    f"{flag(section, 'max_episode_steps')} {steps} is shorter than the planning "
                    f"horizon {horizon} of {where}: no training sequence would fit in an episode"
                )
        default_env = EnvConfig()
        for name, where in STAGE_ENV_FIELDS.items():
            if getattr(self.env, name) != getattr(default_env, name):
                raise ValueError(
                    f"env.{name} {getattr(self.env, name)!r}: each stage sets it, not the env "
                    f"section; use {where}"
                )
        b = self.buffer
        if self.method in TARGET_ONLY and not (b.sim_tracks or b.datasets):
            raise ValueError(
                f"--method {self.method} trains on the target-simulator datasets alone, and "
                "this configuration has none: set --buffer.sim_tracks (or --buffer.datasets)"
            )
        if self.method in ODE_ONLY and not (b.ode_tracks or b.datasets):
            raise ValueError(
                f"--method {self.method} warm-starts on the ODE datasets, and this "
                "configuration has none: set --buffer.ode_tracks (or --buffer.datasets)"
            )

    def finetune_env(self) -> EnvConfig:
        """Environment E of Algorithm 1: finetuning, evaluation, the report's baseline rows
        and the probes drive in it (on `finetune.track` with `finetune.dynamics`)."""
        f = self.finetune
        return dataclasses.replace(
            self.env, surface=f.surface, start=f.start, max_episode_steps=f.max_episode_steps
        )

    def data_env(self, start: str, grip_range: tuple[float, float]) -> EnvConfig:
        """The environment a generated dataset is driven in (stage A, on the optimal surface):
        starts `start` ('line', 'random', or 'mixed' with `buffer.line_start_fraction`),
        `buffer.max_episode_steps`, and its grip range (DatasetSpec.grip_range)."""
        b = self.buffer
        return dataclasses.replace(
            self.env, start=start, max_episode_steps=b.max_episode_steps,
            mixed_line_prob=b.line_start_fraction, grip_scale_range=tuple(grip_range),
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def experiment_dict(self) -> dict[str, Any]:
        """`to_dict` without `method`: what config.json records and the digests cover, so
        every method of one experiment shares its run directory, datasets and buffer. A
        field of ADDED_FIELDS at the value that means 'as before it existed' is left out, so
        run directories made before it was added resume (their config.json and checkpoint
        digests do not name it)."""
        blob = self.to_dict()
        del blob["method"]
        for (section, name), before in ADDED_FIELDS.items():
            if _json(blob[section][name]) == before:
                del blob[section][name]
        for section, cls in ADDED_SECTIONS.items():
            if _json(blob[section]) == _json(dataclasses.asdict(cls())):
                del blob[section]
        return blob

    @classmethod
    def from_dict(cls, blob: dict[str, Any]) -> RunConfig:
        """Inverse of `to_dict`; unknown keys are an error naming them."""
        return _from_dict(cls, blob, "config")


ADDED_FIELDS: dict[tuple[str, str], Any] = {
    ("finetune", "lr_scale"): 1.0,
    ("finetune", "online_ramp_steps"): 0,
    ("sac", "warm_start_steps"): 50_000,
    ("buffer", "ode_grip_range"): [1.0, 1.0],
    ("buffer", "ode_signal"): "all",
    ("buffer", "driver_lookahead_floor_m"): 0.0,
    ("agent", "termination_detach"): False,
    **{("agent", name): None for name in PRESET_FIELDS},
}
"""(section, field) -> its value (as JSON) that reproduces the behaviour before the field
existed, which must be its default: fields added after run directories were made. Add a new
field here when it is added, so that earlier runs (experiment cells above all) resume."""

ADDED_SECTIONS: dict[str, type] = {"env": EnvConfig}
"""Sections added after run directories were made, left out of config.json and the digests
while they hold their defaults (the behaviour before they existed), as ADDED_FIELDS."""

STAGE_ENV_FIELDS: dict[str, str] = {
    "surface": "--finetune.surface (datasets are generated on the optimal surface)",
    "start": "--finetune.start (finetuning) and --buffer.line_start_fraction (datasets)",
    "mixed_line_prob": "--buffer.line_start_fraction",
    "max_episode_steps": "--finetune.max_episode_steps and --buffer.max_episode_steps",
    "grip_scale_range": "--buffer.ode_grip_range",
    "actions": (
        "no flag: every dataset of B_offline and every agent uses ACGym's delta actions at "
        "its rates (pia.env.actions.ACTION_SEMANTICS); a standalone env takes an ActionConfig"
    ),
}
"""EnvConfig fields that RunConfig.env leaves at their defaults (no `--env.*` flag): each stage
sets them (`finetune_env`, `data_env`), and the action convention is fixed for the pipeline."""

NO_FLAG = frozenset(f"env.{name}" for name in STAGE_ENV_FIELDS)
"""RunConfig fields without a command-line flag (pia.pipeline.flags.add_flags `skip`)."""


def _json(value: Any) -> Any:
    return json.loads(json.dumps(value))


def _from_dict(cls, blob: dict[str, Any], where: str):
    if not isinstance(blob, dict):
        raise ValueError(f"{where}: expected an object of {cls.__name__} fields, got {blob!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(blob) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; known: {sorted(fields)}")
    kwargs = {}
    for name, value in blob.items():  # a nested section's errors name their place below
        ftype = fields[name].type
        sub = _NESTED.get(ftype) if isinstance(ftype, str) else None
        if sub is not None:
            kwargs[name] = _from_dict(sub, value, f"{where}.{name}")
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    if cls in _UNFLAGGED:  # their own checks name the field, not the place: add it
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: {err}") from None
    return cls(**kwargs)


_NESTED = {
    "BufferConfig": BufferConfig,
    "AgentConfig": AgentConfig,
    "PretrainConfig": PretrainConfig,
    "FinetuneConfig": FinetuneConfig,
    "FOWMMethodConfig": FOWMMethodConfig,
    "IQLMethodConfig": IQLMethodConfig,
    "SACMethodConfig": SACMethodConfig,
    "EnvConfig": EnvConfig,
    "ActionConfig": ActionConfig,
}
_UNFLAGGED = (EnvConfig, ActionConfig)


def presets(train_tracks: list[str], test_tracks: list[str]) -> dict[str, RunConfig]:
    """The named presets, given the built-in split (12 + 3 train tracks, 3 test tracks).

    `ode` is the TD-MPC2 check of the ODE environment alone (issue 8's evidence; ~44 min on
    one core with the `cpu` model, reference/tdmpc2.md):
    SAC data of the first test track (the oval) on the ODE, offline pretraining, finetuning on
    the same ODE track from rolling starts; bench/tdmpc2_racing.py evaluates it.

    Every other preset follows the paper's main setting, PIA-MBRL-ODE (Section 4.2): simulator
    datasets on training tracks plus ODE datasets of the held-out tracks, then finetuning on a
    held-out track in the target simulator: the second test track, the mid-difficulty one
    (the paper's RBR; the first is the oval, IND's analogue).
    """
    test = test_tracks[1] if len(test_tracks) > 1 else test_tracks[0]
    oval = test_tracks[0]
    smoke = RunConfig(
        name="smoke",
        buffer=BufferConfig(
            sim_tracks=tuple(train_tracks[:1]),
            ode_tracks=(test,),
            episodes=2,
            num_envs=2,
            max_episode_steps=150,
        ),
        agent=AgentConfig(preset="tiny", batch_size=32, num_samples=64, iterations=2,
                          discount=0.97),
        pretrain=PretrainConfig(steps=40, checkpoint_every=20, log_every=10),
        finetune=FinetuneConfig(track=test, episodes=2, max_episode_steps=100,
                                updates_per_step=0.2),
        # test-sized baselines (seconds each): tiny networks, tens of updates
        fowm=FOWMMethodConfig(preset="tiny", mlp_dim=32, enc_dim=16, latent_dim=8,
                              batch_size=32, num_samples=32, num_elites=8, discount=0.97,
                              steps=40),
        iql=IQLMethodConfig(preset="tiny", batch_size=32, gamma=0.97, steps=100),
        sac=SACMethodConfig(preset="tiny", batch_size=32, start_steps=50, warm_start_steps=100),
    )  # fmt: skip
    default = RunConfig(
        name="default",
        buffer=BufferConfig(
            sim_tracks=tuple(train_tracks[:1]),
            ode_tracks=(oval,),
            generator="sac+driver",  # SAC's failed starts beside the driver's good ones
            sac_steps=40000,
            episodes=32,
            num_envs=16,
            max_episode_steps=1500,
        ),
        # the `cpu` model (enc 32 / MLP 64 / latent 32, N 256 x 4, batch 256: reference/
        # pipeline.md, "The model the issue names first"); gamma of Table 18; MPPI searches
        # within 0.1 of the prior's trajectory, where the model was trained ("The standing
        # start"), and picks among its elites at temperature 5, not Table 18's 0.5 ("A sharper
        # elite pick": the elites' values lie within ~1, so 0.5 draws nearly uniformly)
        agent=AgentConfig(preset="cpu", batch_size=256, num_samples=256, iterations=4,
                          discount=0.992, prior_mean=True, max_std=0.1, temperature=5.0),
        pretrain=PretrainConfig(steps=30000, checkpoint_every=1000, log_every=250),
        finetune=FinetuneConfig(track=oval, episodes=8, max_episode_steps=2500,
                                updates_per_step=0.5),
        # CPU baselines, as the TD-MPC2 agent of this preset: FOWM at the `cpu` widths
        # (Table 17's 512-wide nets and batch 1024 take seconds per update on 2 cores),
        # population 256; FOWM and IQL with gamma 0.97 (values must propagate within 30000
        # updates); IQL keeps Table 16's networks (cheap enough); SAC Table 15.
        fowm=FOWMMethodConfig(mlp_dim=64, enc_dim=32, latent_dim=32, batch_size=256,
                              num_samples=256, discount=0.97, steps=30000),
        iql=IQLMethodConfig(gamma=0.97, steps=30000),
    )  # fmt: skip
    # `default`'s recipe (issue 14's: SAC + driver data, Table 18's gamma, MPPI near the
    # prior, elite temperature 5) on twice the tracks, 1.5x the updates and 12 episodes
    mini = RunConfig(
        name="mini",
        buffer=BufferConfig(
            sim_tracks=tuple(train_tracks[:2]),
            ode_tracks=(oval, test),
            generator="sac+driver",
            sac_steps=40000,
            episodes=32,
            num_envs=16,
            max_episode_steps=1500,
        ),
        agent=AgentConfig(preset="cpu", batch_size=256, num_samples=256, iterations=4,
                          discount=0.992, prior_mean=True, max_std=0.1, temperature=5.0),
        pretrain=PretrainConfig(steps=45000, checkpoint_every=1500, log_every=500),
        finetune=FinetuneConfig(track=oval, episodes=12, max_episode_steps=2500,
                                updates_per_step=0.5),
        # CPU baselines, as the TD-MPC2 agent of this preset: FOWM at the `cpu` widths
        # (Table 17's 512-wide nets and batch 1024 take seconds per update on 2 cores),
        # population 256; FOWM and IQL with gamma 0.97 (values must propagate within 45000
        # updates); IQL keeps Table 16's networks (cheap enough); SAC Table 15.
        fowm=FOWMMethodConfig(mlp_dim=64, enc_dim=32, latent_dim=32, batch_size=256,
                              num_samples=256, discount=0.97, steps=45000),
        iql=IQLMethodConfig(gamma=0.97, steps=45000),
    )  # fmt: skip
    paper = RunConfig(
        name="paper",
        buffer=BufferConfig(
            sim_tracks=tuple(train_tracks[:6]),
            ode_tracks=tuple(test_tracks),
            generator="sac",
            sac_steps=6_000_000,
            num_envs=64,
            max_episode_steps=15000,
        ),
        agent=AgentConfig(preset="paper", batch_size=1024),
        pretrain=PretrainConfig(steps=1_000_000, checkpoint_every=10000, log_every=1000),
        finetune=FinetuneConfig(track=test, episodes=50, max_episode_steps=15000),
        # Tables 15-17 as they are; FOWM gets PIA's N_pre (Table 17 gives no offline budget)
        fowm=FOWMMethodConfig(steps=1_000_000),
    )
    ode = RunConfig(
        name="ode",
        buffer=BufferConfig(
            ode_tracks=(test_tracks[0],),
            generator="sac",
            sac_steps=40000,
            num_envs=16,
            max_episode_steps=1500,
        ),
        # the termination head's BCE at 0.1 of [T]'s weight: at 1 training with it cost
        # rolling starts ~7x in distance (3 seeds: 207 against 1,538 m zero-shot, 599
        # against 2,598 m finetuned); the standing-start presets keep 1, where 0.1 cost
        # every lap (reference/tdmpc2.md, "Each choice alone")
        agent=AgentConfig(preset="cpu", batch_size=256, num_samples=256, iterations=4,
                          discount=0.97, termination_coef=0.1),
        pretrain=PretrainConfig(steps=30000, checkpoint_every=1000, log_every=250),
        finetune=FinetuneConfig(track=test_tracks[0], dynamics="ode", episodes=8,
                                max_episode_steps=1500, updates_per_step=0.5, start="random"),
    )  # fmt: skip
    return {c.name: c for c in (smoke, default, mini, paper, ode)}
