"""Learner configuration: every agent parameter of a condition, with the papers' defaults.

Where the papers and the authors' study code disagree (reference.md), both values are
available and the default is stated on the field.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from agent.credit import DelayDistribution, GammaDelay, UniformDelay
from agent.features import RbfWidth, rbf_width_value
from agent.planners.uct import UcbConstant, ucb_constant_value

Algorithm = Literal["vi", "avi", "rvi"]
ALGORITHMS: tuple[str, ...] = ("vi", "avi", "rvi")


@dataclass(frozen=True)
class DelayConfig:
    """The trainer's reaction-delay model used for credit assignment."""

    name: Literal["uniform", "gamma"] = "uniform"
    """``uniform`` (papers and code, default) or ``gamma`` (002's Gamma(2.0, 0.28))."""
    low: float = 0.15
    """Uniform: shortest delay, seconds (code: creditDelay 0.15)."""
    high: float = 0.40
    """Uniform: longest delay, seconds (code: creditDelay + windowSize 0.25)."""
    shape: float = 2.0
    """Gamma: shape k."""
    scale: float = 0.28
    """Gamma: scale θ, seconds."""
    truncate_at: float = 1.2
    """Gamma: longest delay credited, seconds (the density is renormalised below it)."""

    def build(self) -> DelayDistribution:
        if self.name == "uniform":
            return UniformDelay(self.low, self.high)
        if self.name == "gamma":
            return GammaDelay(self.shape, self.scale, self.truncate_at)
        raise ValueError(f"unknown delay model {self.name!r}")


@dataclass(frozen=True)
class LearnerConfig:
    """How one agent learns and plans. Plain data: stored with each condition and run."""

    algorithm: Algorithm = "vi"
    """``vi`` VI-TAMER, ``avi`` aVI-TAMER (UCT-guided), ``rvi`` RVI-TAMER (average reward)."""
    gamma: float = 0.99
    """Discount factor in [0, 1]; γ = 0 is plain TAMER. Ignored by ``rvi`` (γ = 1 semantics)."""
    learning_rate: float = 0.2
    """α of Ĥ's gradient descent (001, footnote 10)."""
    rbf_width: RbfWidth | float = "code"
    """``code`` (default, adjacent activation e^-2), ``paper`` (σ² = 0.05, e^-10) or a number."""
    bias_feature: float = 0.1
    """Value of the constant feature in every action block."""
    delay: DelayConfig = field(default_factory=DelayConfig)
    vi_sweeps_per_step: int = 40
    """VI-TAMER / RVI-TAMER: full sweeps per step (one per 20 ms of an 800 ms step)."""
    avi_updates_per_step: int = 1000
    """aVI-TAMER: TD updates per step (a count, so replays are exact; Figure 11 used 1,000)."""
    avi_depth: int = 40
    """aVI-TAMER: length of each planning trajectory."""
    ucb_constant: UcbConstant = "paper"
    """aVI-TAMER: ``paper`` (1, default), ``code`` (2·10/(1−γ)) or a number."""
    rvi_step_size: float = 0.5
    """RVI-TAMER: aperiodicity-transform step size τ in (0, 1]."""
    tie_tolerance: float = 1e-9
    """Action values within this (relative) distance of the best count as tied."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}; use one of {ALGORITHMS}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if self.learning_rate <= 0:
            raise ValueError("learning rate must be positive")
        rbf_width_value(self.rbf_width)
        if self.algorithm == "avi":
            ucb_constant_value(self.ucb_constant, self.gamma)
        self.delay.build()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LearnerConfig:
        values = dict(data)
        values["delay"] = DelayConfig(**values.get("delay", {}))
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown learner settings: {sorted(unknown)}")
        return cls(**values)
