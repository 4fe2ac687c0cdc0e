"""The step schedule of one live run: a synchronous state machine, no clock and no I/O.

The live driver tells it what happened and when (``now``, monotonic seconds) and it answers
with what to do next, as a ``Moment`` to put in the ticker or a verdict. Each step is chosen
``lead_s`` before it is due and sent when due, so a commit's latency never shows in the
interval the participant sees; each step's interval is ``interval_after(step)`` (longer after
the water: ``agent.timing``). A pause at any time between a step's send and the next choice
skips that choice; once the pause is over, the step on screen gets a fresh interval. After
the last step's interval the page is asked to stop and the run's end awaits its answer.

Every moment carries the schedule's *generation*: stopping or restarting the schedule bumps
it, so moments already in the ticker find a newer generation and are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class ScheduleState(Enum):
    IDLE = "idle"
    """Not stepping: before the page's first ``ready``, or after the run or a stop."""
    STEPPING = "stepping"
    """A step's choice or send is in the ticker."""
    WAITING = "waiting"
    """A choice found the session paused; the schedule goes on when it resumes."""
    STOPPING = "stopping"
    """The last step has had its interval; the page was asked to stop, its answer awaited."""
    ENDING = "ending"
    """The run is being closed."""


class Do(Enum):
    """What the driver does at a moment."""

    CHOOSE = "choose"  # choose (and commit) the next step
    SEND = "send"  # send the step chosen
    END = "end"  # the last step's interval is over: ask the page to stop
    GIVE_UP_WAITING = "give-up-waiting"  # the page did not answer the stop in time


@dataclass(frozen=True)
class Moment:
    do: Do
    at: float
    generation: int


class Choice(Enum):
    """The verdict of a choice moment."""

    STALE = "stale"  # from an earlier generation: nothing to do
    TAKE = "take"  # take the next step now; ``sent`` after its send
    LATER = "later"  # not now (paused since the last send, or busy): see ``next_moment``
    WAIT = "wait"  # paused now: nothing until ``resumed``
    END = "end"  # the run has taken its last step: its end begins now


class StepSchedule:
    def __init__(self, step_s: float, lead_s: float, stop_wait_s: float) -> None:
        self.step_s = step_s
        self.lead_s = lead_s
        self.stop_wait_s = stop_wait_s
        self.state = ScheduleState.IDLE
        self.generation = 0
        self.next_due = 0.0
        """When the next step is to be sent."""
        self.pauses_seen = 0
        """The session's pause count when the last step was sent (or stepping resumed)."""
        self.next_moment: Moment | None = None
        """The moment the last call planned, for the driver to put in its ticker."""

    def _plan(self, do: Do, at: float) -> Moment:
        self.next_moment = Moment(do, at, self.generation)
        return self.next_moment

    def _choice_at_due(self) -> Moment:
        return self._plan(Do.CHOOSE, self.next_due - self.lead_s)

    def start(self, now: float, pauses: int) -> Moment:
        """The page is ready: the first step is due now."""
        self.state = ScheduleState.STEPPING
        self.generation += 1
        self.next_due = now
        self.pauses_seen = pauses
        return self._choice_at_due()

    def stop(self) -> None:
        """No more steps, nor the end of the run, from this schedule."""
        self.state = ScheduleState.IDLE
        self.generation += 1
        self.next_moment = None

    def halt(self) -> None:
        """Disown every moment planned (a step could not be taken or stored); the state stays,
        so a ``ready`` does not start the run afresh."""
        self.generation += 1
        self.next_moment = None

    def current(self, moment_generation: int) -> bool:
        return moment_generation == self.generation

    def choose(
        self,
        now: float,
        generation: int,
        *,
        paused: bool,
        pauses: int,
        busy: bool,
        run_over: bool,
        interval: float,
    ) -> Choice:
        """A choice moment. ``paused``: the session is paused now; ``pauses``: its pause count;
        ``busy``: the page is not taking its messages or the last step is still being planned;
        ``run_over``: the run has taken its last step; ``interval``: that of the step on
        screen (a resumed schedule gives it afresh)."""
        if not self.current(generation) or self.state is not ScheduleState.STEPPING:
            return Choice.STALE
        if paused:
            self.state = ScheduleState.WAITING
            self.next_moment = None
            return Choice.WAIT
        if pauses != self.pauses_seen:  # paused and resumed since the last send
            self._restart(now, pauses, interval)
            return Choice.LATER
        if busy:
            self.next_due = now + self.step_s
            self._choice_at_due()
            return Choice.LATER
        if run_over:  # the last step was taken before a crash or a reconnection
            self.end(now, generation)
            return Choice.END
        self._plan(Do.SEND, self.next_due)
        return Choice.TAKE

    def resumed(self, now: float, pauses: int, interval: float) -> Moment | None:
        """The session is no longer paused; a schedule that waited for it goes on, the step on
        screen getting ``interval`` afresh."""
        if self.state is not ScheduleState.WAITING:
            return None
        self.state = ScheduleState.STEPPING
        return self._restart(now, pauses, interval)

    def _restart(self, now: float, pauses: int, interval: float) -> Moment:
        self.next_due = now + interval
        self.pauses_seen = pauses
        return self._choice_at_due()

    def sent(self, now: float, pauses: int, interval: float, last: bool) -> Moment:
        """A step was sent ``now``; it stays on screen ``interval``. No burst after a delay:
        a schedule a whole step behind starts again from now."""
        self.next_due += interval
        if now - self.next_due > self.step_s:
            self.next_due = now
        self.pauses_seen = pauses
        if last:
            return self._plan(Do.END, self.next_due)
        return self._choice_at_due()

    def end(self, now: float, generation: int) -> bool:
        """The last step's interval is over: True if the driver is to ask the page to stop
        now (``next_moment`` is then the deadline for its answer)."""
        if not self.current(generation) or self.state is not ScheduleState.STEPPING:
            return False
        self.state = ScheduleState.STOPPING
        self._plan(Do.GIVE_UP_WAITING, now + self.stop_wait_s)
        return True

    def stopped(self, run_over: bool) -> bool:
        """The page says it stopped: True if the run ends now. Accepted while awaited, and
        also, once the run has taken its last step, from a page answering the stop of a server
        process that died before the answer came."""
        if self.state is ScheduleState.STOPPING or (
            run_over and self.state is not ScheduleState.ENDING
        ):
            self.state = ScheduleState.ENDING
            self.generation += 1  # the deadline and any moment left are moot
            self.next_moment = None
            return True
        return False

    def give_up_waiting(self, generation: int) -> bool:
        """The deadline for the page's answer: True if the run ends now without it."""
        if not self.current(generation) or self.state is not ScheduleState.STOPPING:
            return False
        self.state = ScheduleState.ENDING
        self.generation += 1
        self.next_moment = None
        return True

    def ended(self) -> None:
        """The run is closed."""
        self.state = ScheduleState.IDLE
        self.next_moment = None
