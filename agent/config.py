"""Learner configuration: every agent parameter of a condition, with its source.

The defaults are what the authors' released study code did (public repository
``bradknox/tamerproject``, paths under ``src/edu/utexas/cs/tamerProject/``), since the
papers' numbers came from it; where the papers describe something else, that is selectable
and named on the field. ``docs/references.md`` tables every such parameter.

A configuration stored before a choice existed loads with the behaviour it ran with
(``agent.stored``), so stored runs replay as they ran.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

from agent.credit import (
    GAMMA_DELAY_SCALE_S,
    GAMMA_DELAY_SHAPE,
    GAMMA_DELAY_TRUNCATE_S,
    UNIFORM_DELAY_S,
    DelayDistribution,
    GammaDelay,
    UniformDelay,
)
from agent.features import RBF_EXPS, RbfExp, RbfWidth, rbf_width_value
from agent.planners.uct import UCB_AT_GAMMA_ONE, UcbAtGammaOne, UcbConstant, ucb_constant_value
from agent.planners.value_iteration import SWEEP_ORDERS, SweepOrder
from agent.reward_model import REWARD_MODELS, RewardModelKind
from agent.stored import learner_settings

Algorithm = Literal["vi", "avi", "rvi"]
ALGORITHMS: tuple[str, ...] = get_args(Algorithm)
"""The planners' names (``agent.planners.registry`` builds each)."""
EpisodeEndCredit = Literal["as-run", "full"]
EPISODE_END_CREDITS: tuple[str, ...] = get_args(EpisodeEndCredit)
PlanFrom = Literal["acted-in", "next"]
PLAN_FROMS: tuple[str, ...] = get_args(PlanFrom)


@dataclass(frozen=True)
class DelayConfig:
    """The trainer's reaction-delay model used for credit assignment."""

    name: Literal["uniform", "gamma"] = "uniform"
    """``uniform`` (papers and code, default) or ``gamma`` (002's Gamma(2.0, 0.28))."""
    low: float = UNIFORM_DELAY_S[0]
    """Uniform: shortest delay, seconds (code: creditDelay)."""
    high: float = UNIFORM_DELAY_S[1]
    """Uniform: longest delay, seconds (code: creditDelay + windowSize)."""
    shape: float = GAMMA_DELAY_SHAPE
    """Gamma: shape k."""
    scale: float = GAMMA_DELAY_SCALE_S
    """Gamma: scale θ, seconds."""
    truncate_at: float = GAMMA_DELAY_TRUNCATE_S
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
    rbf_exp: RbfExp = "fast"
    """The RBFs' exponential: ``fast`` (default: the code's Schraudolph approximation,
    ``FeatGen_RBFs.java:51, 201, 488–495``; a cell's own activation 0.97101) or ``exact``
    (the papers' Gaussians). See ``agent.features``."""
    bias_feature: float = 0.1
    """Value of the constant feature in every action block."""
    delay: DelayConfig = field(default_factory=DelayConfig)
    vi_sweep_interval_s: float | None = 0.02
    """VI-TAMER: one sweep every this many seconds of the study's schedule, as the code's
    sweep timer ran (``DPAgent.java:250–255``; the study's helper
    ``demos/D10LoopmazeVITamerHelper.java:49–52`` sets 20 ms, the release 10 ms): 40 during an
    ordinary 0.8 s step, 130 over the 2.6 s after a move into the water or the pit, all with
    the Ĥ of the decision before them. Counted from the schedule (``agent.timing``), never a
    clock, so replays are exact; the timer's jitter (39 to 41 sweeps a step) is not
    reproduced, nor sweeps while a participant's page is hidden. ``None``:
    ``vi_sweeps_per_step`` at every decision (the papers' "40 a step")."""
    vi_sweeps_per_step: int = 40
    """VI-TAMER with ``vi_sweep_interval_s = None``, and RVI-TAMER: full sweeps per step."""
    vi_sweep_order: SweepOrder = "columns"
    """VI-TAMER's in-place sweep: ``columns`` (default: the code, ``DPAgent.java:274,
    590–613``: column by column, x outer, y inner, skipping the water and the pit, whose
    value stays 0) or ``rows`` (row by row over every state). Where 40 sweeps have not
    converged (γ ≥ 0.9) the order changes V."""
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
    """aVI-TAMER: ``code`` (default: the authors' code, 2·10/(1−γ), 2,000 at γ = 0.99, infinite
    at γ = 1: ``ucb_at_gamma_1``), ``paper`` (1, as the paper states) or a number."""
    ucb_at_gamma_1: UcbAtGammaOne = "uniform"
    """aVI-TAMER at γ = 1, where the code's constant is infinite: ``uniform`` (default: every
    bonus infinite, a uniform pick at every visit of a node, as Java's doubles made the code,
    ``UCTNode.java``, ``getMaxUCTActI``) or ``least-tried`` (the limit c → ∞)."""
    rvi_step_size: float = 0.5
    """RVI-TAMER: aperiodicity-transform step size τ in (0, 1]."""
    tie_tolerance: float = 0.0
    """Action values within this (relative) distance of the best count as tied, then one
    is picked uniformly. 0 (default): exact equality, as the code (``DPAgent.java:730,
    756``); runs stored before this default used 1e-9."""
    episode_end_credit: EpisodeEndCredit = "as-run"
    """Presses at an episode's end: ``as-run`` (default: lost as in the code: episodic, those
    made after the ``agent_end`` tick, one step period after the move into the water or the
    pit was shown, until the next move, ``DPAgent.java:348–349``; continuing, those made
    during that move, before ``agent_end``, ``GeneralAgent.java:650, 708–709``,
    ``DPForceContAgent.java:52–65``) or ``full`` (every press credited by the delay rule,
    the move into the water creditable for the whole 2.6 s it is on screen). The papers do
    not mention the loss. See ``agent.credit``."""
    avi_plan_from: PlanFrom = "acted-in"
    """aVI-TAMER's planning root during a step: ``acted-in`` (default: the state it has just
    acted in, as the code, ``AsynchDPAgent.java:296–319``) or ``next`` (the state it will
    act in next)."""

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
        for name, value, allowed in (
            ("rbf_exp", self.rbf_exp, RBF_EXPS),
            ("vi_sweep_order", self.vi_sweep_order, SWEEP_ORDERS),
            ("episode_end_credit", self.episode_end_credit, EPISODE_END_CREDITS),
            ("avi_plan_from", self.avi_plan_from, PLAN_FROMS),
            ("ucb_at_gamma_1", self.ucb_at_gamma_1, UCB_AT_GAMMA_ONE),
        ):
            if value not in allowed:
                raise ValueError(f"unknown {name} {value!r}; use one of {allowed}")
        if self.vi_sweep_interval_s is not None and not self.vi_sweep_interval_s > 0:
            raise ValueError("the VI sweep interval must be positive (or None for a count)")
        if self.vi_sweeps_per_step < 0:
            raise ValueError("sweeps per step must be >= 0")
        if self.tie_tolerance < 0:
            raise ValueError("the tie tolerance must be >= 0")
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
        values = learner_settings(data)
        values["delay"] = DelayConfig(**values.get("delay", {}))
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown learner settings: {sorted(unknown)}")
        return cls(**values)
