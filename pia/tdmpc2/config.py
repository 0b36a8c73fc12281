"""TD-MPC2 configuration: Table 18 of the paper as a frozen dataclass, plus named presets.

Where Table 18 and the official code [T] disagree, Table 18 wins (reference/tdmpc2.md lists
every difference). Derived sizes are properties and never written back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pia.frozen_config import FrozenConfig

UNCERTAINTY_FORMS = ("tdmpc2", "fowm", "none")
TASK_CONDITIONING = ("all", "none")
ENTROPY_FORMS = ("squashed", "gaussian")


@dataclass(frozen=True)
class TDMPC2Config(FrozenConfig):
    """Hyperparameters of the world model, the MPPI planner and the update (Table 18)."""

    # --- architecture (Table 18, "Architecture (5M)") ---
    enc_dim: int = 256
    """Hidden width of the encoder MLP."""
    mlp_dim: int = 512
    """Hidden width of the dynamics, reward, Q and policy MLPs."""
    latent_dim: int = 512
    """Size of the latent state z; a multiple of `simnorm_dim`."""
    num_enc_layers: int = 2
    """Encoder depth: num_enc_layers - 1 hidden layers of enc_dim, then the latent layer."""
    num_q: int = 5
    """Number of Q-functions in the ensemble."""
    dropout: float = 0.01
    """Dropout rate of the first hidden layer of each Q-function (training only)."""
    simnorm_dim: int = 8
    """SimNorm group size V: the latent is a concatenation of latent_dim / V simplices."""
    num_bins: int = 101
    """Bins of the two-hot discrete regression of reward and value."""
    vmin: float = -10.0
    """Lowest bin centre, in symlog units."""
    vmax: float = 10.0
    """Highest bin centre, in symlog units."""
    log_std_min: float = -10.0
    """Lower bound of the policy prior's log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the policy prior's log standard deviation."""

    # --- planning (Table 18, "Planning") ---
    horizon: int = 3
    """Planning horizon H, also the training sequence length (H + 1 observations)."""
    iterations: int = 6
    """MPPI iterations per plan call."""
    num_samples: int = 512
    """Population size N (policy trajectories included)."""
    num_pi_trajs: int = 24
    """Trajectories of the N drawn from the policy prior (fixed across iterations)."""
    num_elites: int = 64
    """Elites that refit the sampling distribution."""
    min_std: float = 0.05
    """Lower clamp of the sampling std (action units, actions in [-1, 1])."""
    max_std: float = 2.0
    """Upper clamp and initial value of the sampling std."""
    temperature: float = 0.5
    """MPPI temperature: elite weights are softmax(temperature * value)."""
    prior_mean: bool = False
    """MPPI starts every plan from the policy prior's deterministic trajectory (tanh(mu) rolled
    out through the latent model) instead of the last plan's mean shifted one step (False:
    [T] and [J]). With a small `max_std` the planner then searches near the prior, where the
    model was trained, rather than anywhere in [-1, 1]^(H A) (reference/tdmpc2.md,
    "Planning near the prior")."""
    uncertainty: Literal["tdmpc2", "fowm", "none"] = "tdmpc2"
    """Planning penalty (Section 3.4): 'tdmpc2' = coef * |mean Q| * std_k Q at each predicted
    latent (once per latent), 'fowm' = coef * std_k Q at every (z_t, a_t), 'none'."""
    uncertainty_coef: float = 0.005
    """Coefficient of the planning uncertainty penalty (Table 18)."""

    # --- optimisation (Table 18, "Optimization") ---
    batch_size: int = 1024
    """Sequences per update."""
    lr: float = 3e-4
    """Adam learning rate of the world model and the policy prior."""
    enc_lr: float = 3e-4
    """Adam learning rate of the encoder (Table 18; [T] uses 0.3 * lr)."""
    grad_clip_norm: float = 20.0
    """Global gradient-norm clip, applied separately to world model and policy."""
    consistency_coef: float = 10.0
    """Weight of the latent consistency (joint-embedding) loss (Table 18; [T] uses 20)."""
    reward_coef: float = 0.1
    """Weight of the reward cross-entropy."""
    value_coef: float = 0.1
    """Weight of the Q cross-entropy."""
    rho: float = 0.5
    """Temporal weight lambda: step t of a sequence is weighted rho ** t."""
    entropy_coef: float = 3e-4
    """Policy prior entropy coefficient (Table 18; [T] uses 1e-4)."""
    entropy_form: Literal["squashed", "gaussian"] = "squashed"
    """Entropy term of the policy loss. 'squashed': -log pi(a|z) of the tanh-squashed action,
    tanh correction included, as the paper's base tdmpc2-jax [J] (App. G.4); saturated
    actions then cost entropy. 'gaussian': current [T], -A * Gaussian log-prob before the
    tanh correction, which rewards saturation (log-std runs to its cap, reference/tdmpc2.md)."""
    episodic: bool = False
    """Termination head ([T] `episodic`): predicts the store's `terminated` flag from the next
    latent (BCE, `termination_coef`); planning zeroes rewards and the bootstrap Q after a
    predicted termination (p > 0.5). The TD target masks terminal steps either way."""
    termination_coef: float = 1.0
    """Weight of the termination BCE ([T] termination_coef)."""
    termination_detach: bool = False
    """Train the termination head on stop-gradient latents, so its BCE trains the head alone
    and not the encoder and dynamics ([T]: False). Not in [T] or [J]: issue 14's test of
    whether the head's effect on the two starts comes through the latent it shapes."""
    bc_coef: float = 0.0
    """Weight of a behaviour-cloning term on the policy prior: bc_coef * mean_t rho^t
    ||tanh(mu(z_t)) - a_t||^2 / A against the batch's actions (TD3+BC's regulariser, not in
    [T] or [J]; 0 = TD-MPC2 as published). Offline, a prior that only maximises Q walks the
    steering delta to lock where Q barely ranks the first action, and the bootstrap
    Q(z', pi(z')) then values that prior (reference/tdmpc2.md, "Behaviour cloning")."""
    tau: float = 0.01
    """Polyak rate of the target Q-functions."""
    scale_tau: float = 0.01
    """Rate of the running (P5, P95) value-scale estimate S used in the policy loss."""
    discount: float = 0.992
    """Fixed discount gamma (Table 18; [T] derives it from the episode length)."""

    # --- task conditioning (Section 3.4) ---
    task_conditioning: Literal["all", "none"] = "all"
    """'all': one-hot track id + one-hot source id appended to every component input."""
    num_tracks: int = 1
    """One-hot slots for track ids (every track of an experiment, train and test)."""
    num_sources: int = 2
    """One-hot slots for data source ids (0 = ODE, 1 = target simulator)."""

    def __post_init__(self) -> None:
        if self.uncertainty not in UNCERTAINTY_FORMS:
            raise ValueError(f"uncertainty={self.uncertainty!r}; choose from {UNCERTAINTY_FORMS}")
        if self.entropy_form not in ENTROPY_FORMS:
            raise ValueError(f"entropy_form={self.entropy_form!r}; choose from {ENTROPY_FORMS}")
        if self.task_conditioning not in TASK_CONDITIONING:
            raise ValueError(
                f"task_conditioning={self.task_conditioning!r}; choose from {TASK_CONDITIONING}"
            )
        if self.latent_dim % self.simnorm_dim:
            raise ValueError(
                f"latent_dim={self.latent_dim} is not a multiple of simnorm_dim={self.simnorm_dim}"
            )
        if not 0 < self.num_elites <= self.num_samples:
            raise ValueError(f"num_elites={self.num_elites} must be in 1..{self.num_samples}")
        if not 0 <= self.num_pi_trajs < self.num_samples:
            raise ValueError(f"num_pi_trajs={self.num_pi_trajs} must be < {self.num_samples}")
        if self.num_q < 2:
            raise ValueError("num_q must be >= 2 (two random Qs are drawn for targets)")
        if self.num_enc_layers < 1 or self.horizon < 1 or self.iterations < 1:
            raise ValueError("num_enc_layers, horizon and iterations must be >= 1")
        if min(self.num_tracks, self.num_sources) < 1:
            raise ValueError("num_tracks and num_sources must be >= 1")
        if not 0.0 <= self.bc_coef < float("inf"):
            raise ValueError(f"bc_coef={self.bc_coef!r} must be a finite number >= 0")
        if not (0.0 < self.discount < 1.0 and self.min_std <= self.max_std):
            raise ValueError("need 0 < discount < 1 and min_std <= max_std")
        if self.termination_detach and not self.episodic:
            raise ValueError("termination_detach needs episodic: there is no termination head")

    @property
    def task_dim(self) -> int:
        """Width of the conditioning vector appended to every component input."""
        return self.num_tracks + self.num_sources if self.task_conditioning == "all" else 0

    @property
    def num_gaussian(self) -> int:
        """Trajectories drawn from the Gaussian (the rest of the population)."""
        return self.num_samples - self.num_pi_trajs


def paper() -> TDMPC2Config:
    """The paper's 5M-parameter model (Table 18)."""
    return TDMPC2Config()


def small() -> TDMPC2Config:
    """About 1M parameters: half the widths, for CPU experiments."""
    return TDMPC2Config(enc_dim=128, mlp_dim=256, latent_dim=128)


def cpu() -> TDMPC2Config:
    """Sized for learning on a 2-core CPU (reference/benchmarks.md, TD-MPC2 sizes): latent 32
    (4 SimNorm simplices, against tiny's 2), population 256 x 4 iterations with Table 18's
    proportions of elites and policy trajectories."""
    return TDMPC2Config(
        enc_dim=32,
        mlp_dim=64,
        latent_dim=32,
        num_samples=256,
        num_pi_trajs=12,
        num_elites=32,
        iterations=4,
        batch_size=256,
    )


def tiny() -> TDMPC2Config:
    """A few thousand parameters and a small population, for tests (seconds to compile)."""
    return TDMPC2Config(
        enc_dim=16,
        mlp_dim=32,
        latent_dim=16,
        num_samples=32,
        num_pi_trajs=4,
        num_elites=8,
        iterations=2,
        batch_size=8,
    )


PRESETS = {"paper": paper, "small": small, "cpu": cpu, "tiny": tiny}


def preset(name: str, **changes) -> TDMPC2Config:
    """A named preset, optionally with fields changed."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]().replace(**changes)
