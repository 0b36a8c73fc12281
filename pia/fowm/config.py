"""FOWM hyperparameters: Table 17 of the paper (App. G.3) as a frozen dataclass, plus the
official code's [F] values it leaves implicit, and named presets.

Where Table 17 and [F] (`cfgs/config.yaml`) disagree, Table 17 wins; reference/fowm.md lists
each field with its source and every difference. Derived sizes are properties.
"""

from __future__ import annotations

from dataclasses import dataclass

from pia.frozen_config import FrozenConfig

TASK_CONDITIONING = ("all", "none")


@dataclass(frozen=True)
class FOWMConfig(FrozenConfig):
    """TOLD world model (TD-MPC v1), IQL-style value learning, AWR policy, MPPI planner."""

    # --- architecture (Table 17; [F] helper.py) ---
    enc_dim: int = 256
    """Hidden width of the state encoder ([F] enc_dim; not in Table 17)."""
    mlp_dim: int = 512
    """Hidden width of dynamics, reward, policy, Q and V MLPs (Table 17)."""
    latent_dim: int = 50
    """Size of the latent state z (Table 17)."""
    num_q: int = 5
    """Q ensemble size (Table 17)."""

    # --- planning (Table 17; [F] plan) ---
    horizon: int = 5
    """Planning horizon H, also the training sequence length (Table 17)."""
    iterations: int = 1
    """MPPI/CEM iterations per plan call (Table 17)."""
    num_samples: int = 512
    """Gaussian samples N of the population (Table 17 "population size"; [F] adds the policy
    trajectories on top)."""
    mixture_coef: float = 0.1
    """Policy fraction: int(mixture_coef * num_samples) policy trajectories (Table 17)."""
    num_elites: int = 50
    """Elites that refit the sampling distribution (Table 17 "elite fraction 50")."""
    min_std: float = 0.05
    """Lower clamp of the sampling std; also the std of the policy's sampling noise ([F])."""
    max_std: float = 2.0
    """Initial and upper clamp of the sampling std ([F])."""
    temperature: float = 0.5
    """Elite weights softmax(temperature * value) (Table 17)."""
    momentum: float = 0.1
    """mean <- momentum * mean + (1 - momentum) * elite mean (Table 17)."""
    policy_noise_clip: float = 0.3
    """Clip of the policy's truncated-normal noise in planning ([F] `pi(z, std)`)."""
    uncertainty_coef: float = 1.0
    """lambda: penalty lambda * std_k Q_k(z_t, a_t) at every planned step and at
    (z_H, pi(z_H)) (Table 17)."""

    # --- optimisation (Table 17; [F] update) ---
    batch_size: int = 1024
    """Sequences per update (Table 17; [F] 256)."""
    lr: float = 3e-4
    """Adam lr of the world model and of the policy (Table 17)."""
    grad_clip_norm: float = 10.0
    """Global gradient-norm clip, world model and policy separately ([F])."""
    consistency_coef: float = 20.0
    """Latent dynamics (consistency) loss weight (Table 17)."""
    reward_coef: float = 0.5
    """Reward MSE weight (Table 17)."""
    value_coef: float = 0.1
    """Weight of both the Q MSE and the V expectile loss (Table 17)."""
    rho: float = 0.5
    """Temporal coefficient: step t of a sequence is weighted rho ** t (Table 17)."""
    expectile: float = 0.6
    """Expectile tau_e of the V regression (Table 17; [F] 0.7)."""
    awr_beta: float = 1.0
    """AWR temperature: weights exp(beta (Q - V)) (Table 17; [F] `A_scaling` 3)."""
    awr_max_weight: float = 100.0
    """Cap of the exp-advantage weights ([F] update_pi)."""
    target_update_freq: int = 2
    """Polyak update of the target encoder and Qs every this many updates (Table 17)."""
    tau: float = 0.01
    """Polyak rate: target <- 0.99 target + 0.01 online (Table 17 "Polyak 0.99")."""
    discount: float = 0.992
    """Discount gamma (Table 17)."""

    # --- task conditioning (as pia.tdmpc2, Section 3.4; optional) ---
    task_conditioning: str = "none"
    """'all': one-hot track id + one-hot source id appended to every component input (as
    pia.tdmpc2); 'none': FOWM as published (default)."""
    num_tracks: int = 1
    """One-hot slots for track ids."""
    num_sources: int = 2
    """One-hot slots for data source ids (0 = ODE, 1 = target simulator)."""

    def __post_init__(self) -> None:
        if self.task_conditioning not in TASK_CONDITIONING:
            raise ValueError(
                f"task_conditioning={self.task_conditioning!r}; choose from {TASK_CONDITIONING}"
            )
        if self.num_q < 2:
            raise ValueError("num_q must be >= 2 (two random target Qs are drawn)")
        if min(self.horizon, self.iterations, self.num_samples, self.batch_size) < 1:
            raise ValueError("horizon, iterations, num_samples and batch_size must be >= 1")
        if not 0 < self.num_elites <= self.num_samples + self.num_pi_trajs:
            raise ValueError(f"num_elites={self.num_elites} exceeds the population")
        if not 0.0 <= self.mixture_coef < 1.0 or not 0.0 <= self.momentum < 1.0:
            raise ValueError("need 0 <= mixture_coef < 1 and 0 <= momentum < 1")
        if not 0.0 < self.expectile < 1.0:
            raise ValueError(f"expectile must be in (0, 1), got {self.expectile}")
        if not 0.0 < self.discount < 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError("need 0 < discount < 1 and 0 < tau <= 1")
        if self.target_update_freq < 1 or min(self.num_tracks, self.num_sources) < 1:
            raise ValueError("target_update_freq, num_tracks and num_sources must be >= 1")
        if not 0.0 < self.min_std <= self.max_std or self.uncertainty_coef < 0.0:
            raise ValueError("need 0 < min_std <= max_std and uncertainty_coef >= 0")

    @property
    def num_pi_trajs(self) -> int:
        """Policy trajectories added to the population ([F]: int(0.1 * 512) = 51)."""
        return int(self.mixture_coef * self.num_samples)

    @property
    def population(self) -> int:
        """Trajectories scored per iteration: Gaussian samples, then policy trajectories."""
        return self.num_samples + self.num_pi_trajs

    @property
    def task_dim(self) -> int:
        """Width of the one-hot conditioning vector (0 without task conditioning)."""
        return self.num_tracks + self.num_sources if self.task_conditioning == "all" else 0


def paper() -> FOWMConfig:
    """Table 17 exactly (plus [F] for what it leaves out)."""
    return FOWMConfig()


def default() -> FOWMConfig:
    """CPU preset: the paper's algorithm with half-width MLPs (256), encoder 128 and batch 256
    ([F]'s own batch). On 2 CPU cores a paper-size update (batch 1024, MLP 512, H 5) takes
    seconds, so an evidence run would take days; planning values are unchanged (1 iteration
    of 512 + 51 samples is cheap)."""
    return FOWMConfig(enc_dim=128, mlp_dim=256, batch_size=256)


def tiny() -> FOWMConfig:
    """A few thousand parameters and a population of 32 + 3, for tests (seconds to compile)."""
    return FOWMConfig(
        enc_dim=16,
        mlp_dim=32,
        latent_dim=8,
        num_q=3,
        horizon=3,
        iterations=2,
        num_samples=32,
        num_elites=8,
        batch_size=8,
    )


PRESETS = {"paper": paper, "default": default, "tiny": tiny}


def preset(name: str, **changes) -> FOWMConfig:
    """A named preset, optionally with fields changed."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]().replace(**changes)
