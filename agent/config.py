"""Learner configuration: every agent parameter of a condition, with the papers' defaults.

Where the papers and the authors' study code disagree (reference.md), both values are
available and the default is stated on the field.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

from agent.credit import DelayDistribution, GammaDelay, UniformDelay
from agent.features import RbfWidth, rbf_width_value
from agent.planners.uct import UcbConstant, ucb_constant_value
from agent.reward_model import REWARD_MODELS, RewardModelKind

Algorithm = Literal["vi", "avi", "rvi"]
ALGORITHMS: tuple[str, ...] = get_args(Algorithm)
"""The planners' names (``agent.planners.registry`` builds each)."""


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
    reward_model: RewardModelKind = "linear"
    """Ĥ: ``linear`` (default, the grid-world studies: RBF features, gradient descent) or
    ``knn`` (the Nexi robot, 003: k-nearest neighbours per action, k = ⌊√n⌋; see
    ``agent.reward_model``)."""
    learning_rate: float = 0.2
    """α of the linear Ĥ's gradient descent (001, footnote 10)."""
    rbf_width: RbfWidth | float = "code"
    """``code`` (default, adjacent activation e^-2), ``paper`` (σ² = 0.05, e^-10) or a number."""
    bias_feature: float = 0.1
    """Value of the constant feature in every action block."""
    delay: DelayConfig = field(default_factory=DelayConfig)
    vi_sweeps_per_step: int = 40
    """VI-TAMER / RVI-TAMER: full sweeps per step (one per 20 ms of an 800 ms step)."""
    avi_trajectories_per_step: int | None = 1000
    """aVI-TAMER: planning trajectories per step, each of ``avi_depth`` TD updates at most.

    A count, not a time, so replays are exact. The authors' code counts planning samples the
    same way (``AsynchDPAgent.numMCSamples``); Figure 11 of the main paper used 1,000, and
    the study's per-subject medians were 589 (aVI-cont) and 1,004 (aVI-epis) a step."""
    avi_updates_per_step: int | None = None
    """aVI-TAMER, runs stored before the budget was counted in trajectories: their budget in
    TD updates (the last trajectory of a step cut short at it). Set only by those runs'
    stored configuration, which leaves ``avi_trajectories_per_step`` unset."""
    avi_depth: int = 40
    """aVI-TAMER: length of each planning trajectory (the code's PLANNING_DEPTH in the study)."""
    ucb_constant: UcbConstant = "code"
    """aVI-TAMER: ``code`` (default: the authors' code, 2·10/(1−γ), 2,000 at γ = 0.99, the limit
    c → ∞ at γ = 1, see ``agent.planners.uct``), ``paper`` (1, as the paper states) or a number."""
    rvi_step_size: float = 0.5
    """RVI-TAMER: aperiodicity-transform step size τ in (0, 1]."""
    tie_tolerance: float = 1e-9
    """Action values within this (relative) distance of the best count as tied."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}; use one of {ALGORITHMS}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError("γ must be in [0, 1]")
        if self.reward_model not in REWARD_MODELS:
            raise ValueError(
                f"unknown reward model {self.reward_model!r}; use one of {REWARD_MODELS}"
            )
        if self.learning_rate <= 0:
            raise ValueError("learning rate must be positive")
        rbf_width_value(self.rbf_width)
        if (self.avi_trajectories_per_step is None) == (self.avi_updates_per_step is None):
            raise ValueError(
                "give the aVI-TAMER budget once: avi_trajectories_per_step, or (a run "
                "stored before trajectories were counted) avi_updates_per_step"
            )
        budget = self.avi_trajectories_per_step or self.avi_updates_per_step or 0
        if budget < 0 or self.avi_depth < 1:
            raise ValueError("the aVI-TAMER budget must be >= 0 and its depth >= 1")
        ucb_constant_value(self.ucb_constant, self.gamma)
        self.delay.build()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LearnerConfig:
        values = dict(data)
        values["delay"] = DelayConfig(**values.get("delay", {}))
        if values.get("avi_updates_per_step") is not None:
            # stored before the budget was counted in trajectories: the budget it ran with
            values.setdefault("avi_trajectories_per_step", None)
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown learner settings: {sorted(unknown)}")
        return cls(**values)
