"""Simulated human trainers: they watch the steps a participant would see and press keys.

Pure and seeded: every random draw comes from the generator passed in. What the parameters
rest on (seeds in ``shared/seeds``):

* **Reaction delay.** TAMER models the delay between the event a trainer reacts to and the
  press as Uniform(0.15 s, 0.40 s) (001, fn. 10; the authors' code) and proposes
  Gamma(2.0, 0.28) (002); the robot study used Uniform(0.2 s, 0.8 s) (003). Default here:
  0.10 s + Gamma(2, 0.16), mean 0.42 s, about 90 % within 0.15–0.8 s.
* **Positive bias.** Trainers give more positive than negative reward (001: the premise of
  the positive-circuits problem; the issue quotes 45 of 46 trainers), and 66.7 % of trainers
  in the grid-world study created at least one positive circuit (000), i.e. rewarded some
  move that does not lead towards the goal. Modelled by ``positive_bias``: a harmless
  non-optimal move is rewarded instead of punished with that probability.
* **Policy shaping.** Trainers reward moves "as they would have acted" and punish others
  (000, "The experiment": "rewarding every time the agent acts as they would have acted").
* **Goal celebration.** "Rewarding highly when the agent reaches the goal" (000): a burst.
* **Rate conveys intensity.** Presses come in bursts (002: frequency of feedback as
  intensity), so a response is sometimes several presses ``burst_gap`` apart.
* **Adaptation.** Successful trainers at low γ gave more negative reward (000), and a trainer
  facing an unresponsive agent punishes more: after ``patience`` steps without reaching the
  water, punishment becomes more likely by ``adaptation``.
* **Mistakes.** A press of the wrong key with probability ``mistake_rate``.
* **Inattention.** Not every step gets a response (``react_probability``): the papers'
  exclusion of trainers with fewer than 2 presses per 100 steps shows rates vary widely.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from agent.gridworld import Cell, Task, optimal_actions


@dataclass(frozen=True)
class TrainerProfile:
    """One trainer's habits."""

    name: str
    react_probability: float = 0.6
    """Chance of responding at all to a given step."""
    delay_offset: float = 0.10
    """Shortest possible reaction, seconds."""
    delay_shape: float = 2.0
    delay_scale: float = 0.16
    """Reaction delay = offset + Gamma(shape, scale) seconds."""
    burst_probability: float = 0.15
    """Chance a response is a burst of 2 … ``burst_max`` presses."""
    burst_max: int = 3
    burst_gap: float = 0.12
    """Seconds between the presses of a burst."""
    reward_optimal: float = 0.9
    """Chance a move along a shortest path to the water is rewarded (if reacted to)."""
    punish_suboptimal: float = 0.8
    """Chance any other move is punished (if reacted to and not forgiven by positive bias)."""
    positive_bias: float = 0.3
    """Chance a harmless non-optimal move (not a bump into a wall, not into the pit) is
    rewarded instead."""
    celebration_presses: int = 3
    """Rewards pressed when the robot reaches the water (0: none)."""
    mistake_rate: float = 0.03
    """Chance a press has the wrong sign."""
    patience: int = 60
    """Steps without reaching the water before the trainer adapts."""
    adaptation: float = 0.0
    """Extra chance of punishing non-optimal moves, and less positive bias, once impatient."""

    def jittered(self, rng: np.random.Generator, spread: float = 0.2) -> TrainerProfile:
        """An individual: rates and delays varied by up to ±``spread`` (relative)."""

        def vary(value: float, top: float = 1.0) -> float:
            return float(min(top, max(0.0, value * (1 + rng.uniform(-spread, spread)))))

        return replace(
            self,
            react_probability=vary(self.react_probability),
            delay_scale=vary(self.delay_scale, top=10.0),
            reward_optimal=vary(self.reward_optimal),
            punish_suboptimal=vary(self.punish_suboptimal),
            positive_bias=vary(self.positive_bias),
        )


@dataclass(frozen=True)
class SeenStep:
    """What the participant's screen showed: the move from ``prev`` to ``cell``."""

    step: int
    prev: Cell
    cell: Cell
    action: int
    goal: bool
    pit: bool


class SimulatedTrainer:
    """A trainer with a profile, who knows the maze (they drove it in the control period)."""

    def __init__(self, task: Task, profile: TrainerProfile, rng: np.random.Generator) -> None:
        self.task = task
        self.profile = profile
        self.rng = rng
        self.best = optimal_actions(task)
        self.steps_since_goal = 0

    def _sign(self, seen: SeenStep) -> float:
        """+1 reward, −1 punish or 0 (no press) for one seen move."""
        p, rng = self.profile, self.rng
        if seen.pit:
            return -1.0
        state = self.task.state_of(seen.prev)
        if seen.action in self.best[state]:
            return 1.0 if rng.random() < p.reward_optimal else 0.0
        impatient = self.steps_since_goal > p.patience
        punish = min(1.0, p.punish_suboptimal + (p.adaptation if impatient else 0.0))
        bias = max(0.0, p.positive_bias - (p.adaptation if impatient else 0.0))
        harmless = seen.prev != seen.cell
        if harmless and rng.random() < bias:
            return 1.0
        return -1.0 if rng.random() < punish else 0.0

    def react(self, seen: SeenStep, shown_at: float) -> list[tuple[float, float]]:
        """The presses (time, value) this trainer makes in response to ``seen``."""
        p, rng = self.profile, self.rng
        self.steps_since_goal = 0 if seen.goal else self.steps_since_goal + 1
        presses: list[tuple[float, float]] = []
        if seen.goal and p.celebration_presses:
            start = shown_at + p.delay_offset + rng.gamma(p.delay_shape, p.delay_scale)
            presses += [(start + i * p.burst_gap, 1.0) for i in range(p.celebration_presses)]
        elif rng.random() < p.react_probability:
            sign = self._sign(seen)
            if sign:
                count = 1
                if rng.random() < p.burst_probability:
                    count = int(rng.integers(2, p.burst_max + 1))
                start = shown_at + p.delay_offset + rng.gamma(p.delay_shape, p.delay_scale)
                presses += [(start + i * p.burst_gap, sign) for i in range(count)]
        return [(t, -v if rng.random() < p.mistake_rate else v) for t, v in presses]


@dataclass(frozen=True)
class Population:
    """A named mix of trainer archetypes; each simulated participant draws one and varies it."""

    name: str
    description: str
    archetypes: tuple[tuple[float, TrainerProfile], ...]

    def draw(self, rng: np.random.Generator) -> TrainerProfile:
        weights = np.array([w for w, _ in self.archetypes])
        index = int(rng.choice(len(self.archetypes), p=weights / weights.sum()))
        return self.archetypes[index][1].jittered(rng)


POSITIVE_SHAPER = TrainerProfile("positive-shaper", positive_bias=0.45, punish_suboptimal=0.55)
BALANCED_SHAPER = TrainerProfile("balanced-shaper", positive_bias=0.05, punish_suboptimal=0.9)
CELEBRATOR = TrainerProfile(
    "celebrator",
    react_probability=0.45,
    positive_bias=0.6,
    punish_suboptimal=0.25,
    celebration_presses=6,
    burst_probability=0.35,
)
ADAPTER = TrainerProfile("adapter", positive_bias=0.4, punish_suboptimal=0.5, adaptation=0.4)
PUNISHER = TrainerProfile(
    "punisher", reward_optimal=0.3, positive_bias=0.0, punish_suboptimal=0.95, celebration_presses=1
)
SPARSE = TrainerProfile("sparse", react_probability=0.08, positive_bias=0.3)

POPULATIONS: dict[str, Population] = {
    p.name: p
    for p in (
        Population(
            "crowd",
            "As the seeds describe crowd trainers: mostly positive, many rewarding harmless "
            "moves (positive circuits), some celebrating, some adapting; a few barely "
            "compliant.",
            (
                (0.45, POSITIVE_SHAPER),
                (0.2, BALANCED_SHAPER),
                (0.15, CELEBRATOR),
                (0.15, ADAPTER),
                (0.05, SPARSE),
            ),
        ),
        Population(
            "balanced",
            "Careful shapers: reward shortest-path moves, punish the rest, little bias.",
            ((1.0, BALANCED_SHAPER),),
        ),
        Population(
            "negative",
            "Trainers who mostly punish mistakes and rarely reward.",
            ((1.0, PUNISHER),),
        ),
        Population(
            "positive",
            "Trainers who reward generously: the positive-circuits worst case.",
            ((0.5, CELEBRATOR), (0.5, POSITIVE_SHAPER)),
        ),
    )
}


def get_population(name: str) -> Population:
    if name not in POPULATIONS:
        raise KeyError(f"unknown population {name!r}; populations: {', '.join(POPULATIONS)}")
    return POPULATIONS[name]
