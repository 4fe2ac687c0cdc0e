"""The TAMER learner as a pure, replayable object driven by explicit events.

Events carry their own participant times; the learner reads no clock, does no I/O and draws
randomness only from its own seeded generator. The order of work at a step boundary follows
the authors' loop: finish credit → update Ĥ → tabulate Ĥ → choose the action; then the
planning that, live, runs during the step (VI sweeps, as many as the step's scheduled time
holds; UCT trajectories from the state just acted in, as the released code, or from the next
one) is done at once, so it is part of the same event (a driver may instead leave it pending
and run it on another thread: ``act(plan=False)``).

Same configuration + seed + event sequence ⇒ bit-identical actions, weights, values and
update counts. ``snapshot()`` returns plain JSON-serialisable data; ``Learner.restore``
continues exactly as if never stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.config import LearnerConfig
from agent.credit import CreditAssigner, EpisodeEndLoss, FinishedStep, Press
from agent.features import FloatArray, state_features
from agent.gridworld import Task, TaskSpec, make_task
from agent.planners import UctValueIteration, build_planner, planner_from_dict
from agent.reward_model import build_reward_model
from agent.timing import StudyClock

SNAPSHOT_VERSION = 1


@dataclass(frozen=True)
class Decision:
    """What one step boundary produced."""

    step: int
    state: int
    action: int
    finished: tuple[FinishedStep, ...]
    td_updates: int


class Learner:
    def __init__(
        self, task: Task, config: LearnerConfig, seed: int, clock: StudyClock | None = None
    ) -> None:
        self.task = task
        self.config = config
        self.seed = seed
        self.clock = clock or StudyClock()
        """The schedule the run is driven at: what the released code did by elapsed time
        (sweeps, the ``agent_end`` tick) is counted from it."""
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self.features = state_features(task, config.rbf_width, config.bias_feature, config.rbf_exp)
        self.model = build_reward_model(
            config.reward_model, self.features, task.cells, config.learning_rate
        )
        loss = (
            EpisodeEndLoss(task.spec.episodic, self.clock.step_s)
            if config.episode_end_credit == "as-run"
            else None
        )
        self.credit = CreditAssigner(config.delay.build(), episode_end_loss=loss)
        self.planner = build_planner(task, config)
        self.H: FloatArray = self.model.table()
        self.steps_taken = 0
        self.td_updates_total = 0
        self.pending_plan: tuple[int, FloatArray, float] | None = None
        """The planning a step left for the driver to run: (from state, priorities, the
        step's scheduled seconds). Ĥ cannot change meanwhile (nothing that learns may run
        until the plan has)."""

    # --- events -------------------------------------------------------------------------
    def step_shown(self, step: int, participant_time: float) -> None:
        """The browser drew step ``step`` at ``participant_time`` (seconds)."""
        self.credit.step_shown(step, participant_time)

    def press(self, seq: int, value: float, participant_time: float, step_on_screen: int) -> None:
        """A credited key went down at ``participant_time`` (seconds) with reward ``value``."""
        self.credit.add_press(Press(seq, value, participant_time, step_on_screen))

    def act(
        self,
        state: int,
        participant_now: float | None = None,
        forced: int | None = None,
        *,
        plan: bool = True,
    ) -> Decision:
        """The next action is due at ``state``; ``participant_now`` is the latest participant
        time the driver has evidence for (no press stamped before it is still to come), which
        lets steps finish without waiting for the next press or report; never a guess, or a
        press could lose credit. Returns the action and the samples learned from.

        ``forced`` makes the learner take a given action instead of its own choice: analysis
        uses it to put a learner through a logged trajectory (the heat maps, a target
        behaviour's agreement). The choice it replaces is still made, so the learner's
        random draws (ties, then the planner's priorities) are those of the run it follows:
        a forced replay of a run's own learner is that learner, bit for bit.

        With ``plan=False`` the step's planning is left pending (the decision's
        ``td_updates`` is 0) for the driver to run with ``run_pending_plan``, on another
        thread if it likes: planning reads only Ĥ and the random priorities drawn here, and
        writes only the planner's values, so presses and "shown" reports may be given to the
        learner meanwhile and the result is the same as planning at once. Nothing else may
        be asked of the learner until the plan has run."""
        self._no_plan_pending()
        self.credit.advance_clock(participant_now)
        finished = self._learn(self.credit.finish_ready())
        chosen = self._greedy_action(state)
        action = chosen if forced is None else forced
        step = self.steps_taken
        ends_episode = bool(self.task.terminal[self.task.env_next[state, action]])
        self.credit.add_step(step, state, action, ends_episode)
        self.steps_taken += 1
        root = (
            state
            if self.config.avi_plan_from == "acted-in"
            else self.task.position_after(state, action)
        )
        seconds = self.clock.seconds_to_next_step(ends_episode)
        self.pending_plan = (root, self._priority(), seconds)
        td_updates = self.run_pending_plan() if plan else 0
        return Decision(step, state, action, tuple(finished), td_updates)

    def run_pending_plan(self) -> int:
        """The planning left pending by ``act(plan=False)``; returns its TD updates."""
        assert self.pending_plan is not None, "no planning is pending"
        state, priority, seconds = self.pending_plan
        updates = self.planner.plan(self.H, state, priority, seconds)
        self.td_updates_total += updates
        self.pending_plan = None
        return updates

    def finish(self, participant_end: float | None = None) -> tuple[FinishedStep, ...]:
        """The run ended: the last step stayed on screen until ``participant_end``."""
        self._no_plan_pending()
        self.credit.advance_clock(participant_end)
        return tuple(self._learn(self.credit.finish_all(participant_end)))

    # --- internals ----------------------------------------------------------------------
    def _learn(self, finished: list[FinishedStep]) -> list[FinishedStep]:
        learned = False
        for sample in finished:
            if self.model.learns_from(credited=bool(sample.credits)):
                self.model.update(sample.state, sample.action, sample.label)
                learned = True
        if learned:
            self.H = self.model.table()
        return finished

    def _greedy_action(self, state: int) -> int:
        tied = self.greedy_actions(state)
        if len(tied) == 1:
            return tied[0]
        return tied[int(self.rng.integers(len(tied)))]

    def _priority(self) -> FloatArray:
        """This step's random tie-breaking priorities for the planner (drawn in step order)."""
        if isinstance(self.planner, UctValueIteration):
            return self.rng.random(self.H.shape)
        return self.H  # unused by full sweeps

    def _no_plan_pending(self) -> None:
        if self.pending_plan is not None:
            raise RuntimeError("the last step's planning has not run yet")

    @property
    def plans_off_loop(self) -> bool:
        """Whether a step's planning is heavy enough to run on a planning thread."""
        return self.planner.heavy

    # --- read access for analysis --------------------------------------------------------
    def greedy_actions(self, state: int) -> list[int]:
        """All actions whose value is within the tie tolerance of the best."""
        self._no_plan_pending()
        values: list[float] = self.planner.action_values(self.H, state).tolist()
        best = max(values)
        threshold = best - self.config.tie_tolerance * max(1.0, abs(best))
        return [a for a, value in enumerate(values) if value >= threshold]

    def reward_table(self) -> FloatArray:
        return self.H.copy()

    def state_values(self) -> FloatArray:
        self._no_plan_pending()
        return self.planner.state_values(self.H)

    def action_value_table(self) -> FloatArray:
        return np.array([self.planner.action_values(self.H, s) for s in range(self.task.n_states)])

    def greedy_policy(self) -> list[int]:
        """One greedy action per state (the lowest-numbered among ties, for reproducibility)."""
        return [self.greedy_actions(s)[0] for s in range(self.task.n_states)]

    @property
    def reward_updates(self) -> int:
        return self.model.updates

    # --- snapshots ----------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        self._no_plan_pending()
        return {
            "version": SNAPSHOT_VERSION,
            "task": self.task.spec.to_dict(),
            "config": self.config.to_dict(),
            "seed": self.seed,
            "clock": self.clock.to_dict(),
            "rng": self.rng.bit_generator.state,
            **self.model.to_dict(),  # the linear model's "weights", k-NN's "samples"
            "credit": self.credit.to_dict(),
            "planner": self.planner.to_dict(),
            "steps_taken": self.steps_taken,
            "td_updates_total": self.td_updates_total,
        }

    @classmethod
    def restore(cls, data: dict[str, Any]) -> Learner:
        if data.get("version") != SNAPSHOT_VERSION:
            raise ValueError(f"unsupported snapshot version {data.get('version')!r}")
        task = make_task(TaskSpec.from_dict(data["task"]))
        clock = StudyClock.of({"timing": data.get("clock")})
        learner = cls(task, LearnerConfig.from_dict(data["config"]), int(data["seed"]), clock)
        learner.rng.bit_generator.state = data["rng"]
        learner.model.load(data)
        learner.credit = CreditAssigner.from_dict(data["credit"])
        learner.planner = planner_from_dict(task, data["planner"])
        learner.H = learner.model.table()
        learner.steps_taken = int(data["steps_taken"])
        learner.td_updates_total = int(data["td_updates_total"])
        return learner
