"""SAC hyperparameters: Table 15 of the paper (G.1) plus the discor.pytorch defaults it leaves
implicit (github.com/toshikwa/discor.pytorch; reference/sac.md). One frozen dataclass, one
reason per field."""

from __future__ import annotations

from dataclasses import dataclass

from pia.frozen_config import FrozenConfig


@dataclass(frozen=True)
class SACConfig(FrozenConfig):
    """Soft actor-critic with n-step returns, two Q functions and automatic entropy tuning."""

    batch_size: int = 128
    """Transitions per gradient step (Table 15)."""
    gamma: float = 0.992
    """Discount factor per 25 Hz step (Table 15)."""
    n_step: int = 3
    """Rewards summed into one n-step return (Table 15)."""
    policy_lr: float = 3e-4
    """Adam learning rate of the policy (Table 15)."""
    q_lr: float = 3e-4
    """Adam learning rate of both Q functions, one optimiser over the pair (Table 15)."""
    alpha_lr: float = 3e-4
    """Adam learning rate of log alpha, the entropy temperature (Table 15)."""
    policy_hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of the policy MLP, ReLU (Table 15)."""
    q_hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of each Q MLP, ReLU (Table 15)."""
    tau: float = 0.005
    """Polyak coefficient of the target Q update, theta' <- (1 - tau) theta' + tau theta
    (Table 15)."""
    num_q: int = 2
    """Number of Q functions; the target and the policy loss use their minimum (Table 15)."""
    start_steps: int = 2000
    """Environment steps with uniform random actions before the policy acts and updates begin
    (Table 15)."""
    update_interval: int = 1
    """Environment steps between gradient updates per env (Table 15: every step)."""
    memory_size: int = 10_000_000
    """Replay capacity in transitions (Table 15); the online buffer allocates min(this,
    total steps)."""
    init_log_alpha: float = 0.0
    """Initial log temperature, alpha_0 = 1 (discor.pytorch default)."""
    log_std_min: float = -20.0
    """Lower clamp of the policy log standard deviation (discor.pytorch)."""
    log_std_max: float = 2.0
    """Upper clamp of the policy log standard deviation (discor.pytorch)."""
    tail_discount: str = "exact"
    """Bootstrap discount of an n-step tail flushed at an episode end with m < n rewards:
    "exact" uses gamma^m (correct; our default), "original" uses gamma^n as discor.pytorch
    does (over-discounts tails after a time-limit truncation)."""
    log_prob_eps: float = 1e-6
    """Epsilon in the tanh log-det correction log(1 - a^2 + eps) (discor.pytorch); 0 selects
    the exact, numerically stable form 2 (log 2 - u - softplus(-2u))."""

    def __post_init__(self) -> None:
        if self.tail_discount not in ("exact", "original"):
            raise ValueError(
                f"tail_discount must be 'exact' or 'original', got {self.tail_discount!r}"
            )
        for name in ("batch_size", "n_step", "num_q", "update_interval"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if self.start_steps < 0:
            raise ValueError(f"start_steps must be >= 0, got {self.start_steps}")


PAPER = SACConfig()
"""Table 15 exactly."""

SMOKE = SACConfig(batch_size=16, policy_hidden=(32, 32), q_hidden=(32, 32), start_steps=50)
"""Tiny networks for tests and CLI smoke runs."""

TINY = SACConfig(batch_size=16, policy_hidden=(16,), q_hidden=(16,), start_steps=50)
"""One hidden layer of 16: the unit tests (fast to compile)."""
