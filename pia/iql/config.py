"""IQL hyperparameters: Table 16 of the paper (App. G.2) plus the official code's defaults it
leaves implicit (reference/iql.md maps each field to its source).

One frozen dataclass, a reason per field; presets `paper`, `default` and `tiny`.
"""

from __future__ import annotations

from dataclasses import dataclass

from pia.frozen_config import FrozenConfig

LR_SCHEDULES = ("cosine", "constant")


@dataclass(frozen=True)
class IQLConfig(FrozenConfig):
    """Implicit Q-learning: expectile V, twin Q on r + gamma V(s'), AWR Gaussian policy."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of the actor, the value V and each critic Q, ReLU (Table 16)."""
    batch_size: int = 256
    """Transitions per gradient step (Table 16)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor (Table 16), decayed by `actor_lr_schedule`."""
    value_lr: float = 3e-4
    """Adam learning rate of V (Table 16)."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin critic, one optimiser over both (Table 16)."""
    gamma: float = 0.992
    """Discount per step (Table 16; the official default is 0.99)."""
    expectile: float = 0.6
    """Expectile tau_e of the V regression: weight tau_e where Q - V > 0 (Table 16)."""
    temperature: float = 1.0
    """AWR inverse temperature beta: weights exp(beta (Q - V)) (Table 16; the official code
    multiplies by its `temperature`, so it is beta, not 1 / beta)."""
    max_weight: float = 100.0
    """Cap of the exp-advantage weight (official `actor.py`)."""
    tau: float = 0.005
    """Polyak rate of the target critic, every update (official default)."""
    log_std_min: float = -5.0
    """Lower clip of the state-independent policy log-std (official `learner.py`)."""
    log_std_max: float = 2.0
    """Upper clip of the policy log-std (official `policy.py`)."""
    actor_lr_schedule: str = "cosine"
    """'cosine': actor lr 3e-4 * (1 + cos(pi t / T)) / 2 over T = `num_updates` (official
    offline default); 'constant' as its fine-tuning config."""
    num_updates: int = 3_000_000
    """Planned gradient steps T of the offline run, the cosine horizon (Table 16: 3e6)."""
    action_clip_eps: float = 1e-5
    """Dataset actions are clipped to +-(1 - eps) (official `dataset_utils.py`)."""

    def __post_init__(self) -> None:
        if self.actor_lr_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"actor_lr_schedule={self.actor_lr_schedule!r}; choose from {LR_SCHEDULES}"
            )
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must be non-empty positive widths, got {self.hidden}")
        if self.batch_size < 1 or self.num_updates < 1:
            raise ValueError("batch_size and num_updates must be >= 1")
        if not 0.0 < self.expectile < 1.0:
            raise ValueError(f"expectile must be in (0, 1), got {self.expectile}")
        if not 0.0 < self.gamma < 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError("need 0 < gamma < 1 and 0 < tau <= 1")
        if self.temperature < 0.0 or self.max_weight <= 0.0:
            raise ValueError("need temperature >= 0 and max_weight > 0")
        if self.log_std_min > self.log_std_max:
            raise ValueError("log_std_min > log_std_max")


def paper() -> IQLConfig:
    """Table 16 exactly."""
    return IQLConfig()


def default() -> IQLConfig:
    """Table 16 networks (IQL is cheap enough for a CPU) with a 100k-step cosine horizon, the
    length of a CPU run; set `num_updates` to the run's real length."""
    return IQLConfig(num_updates=100_000)


def tiny() -> IQLConfig:
    """One hidden layer of 16 and batch 8: unit tests (fast to compile)."""
    return IQLConfig(hidden=(16,), batch_size=8, num_updates=1000)


PRESETS = {"paper": paper, "default": default, "tiny": tiny}


def preset(name: str, **changes) -> IQLConfig:
    """A named preset, optionally with fields changed."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]().replace(**changes)
