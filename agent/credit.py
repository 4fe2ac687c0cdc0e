"""Credit assignment of key presses to steps over the trainer's reaction delay.

All times are on the *participant's* timeline: when the browser drew a step, when a key went
down (``performance.now()`` in seconds). Step k is on screen during ``[t_k, t_{k+1})``. A press
at τ gives step k the probability that the trainer's delay fell in ``(τ − t_{k+1}, τ − t_k]``,
i.e. ``G(τ − t_k) − G(τ − t_{k+1})`` where G is the delay's cumulative distribution. With the
default Uniform(0.15 s, 0.40 s) delay this is ``|[τ−0.40, τ−0.15] ∩ [t_k, t_{k+1})| / 0.25``
(the authors' code: creditDelay 0.15, windowSize 0.25), so one press's credits sum to 1.

A step is *finished* once no press can still credit it: its successor has been shown and the
participant's clock has passed ``t_{k+1} + max_delay``. Its label is the credit-weighted sum
of presses and it becomes one training sample, label 0 included (001, footnote 10).

The clock advances only with times the driver has evidence for: a "shown" report, a press,
or the driver's ``advance_clock`` (the live driver passes the latest participant time the
page has reported, after which it has sent no earlier press: ``docs/protocol.md``). Presses
may arrive before the "shown" report of the step they credit; they are kept until every step
they can credit is finished. A press stamped before a step it would have credited was
finished (``too_late``) loses that share, since the learner has already learned from the
step; the credits it did give are reported, so the loss is visible in the log.

**Presses lost at an episode's end** (``EpisodeEndLoss``, the default ``episode_end_credit =
"as-run"``). The released code's agents drop some presses around a move into the water (or
the pit), and a lost press credits no step at all:

* episodic (``DPAgent``): those made after the ``agent_end`` tick, one step period after the
  move was shown, until the next move is shown (1.8 s of the 2.6 s the move is on screen):
  the episode's first ``agent_step`` does not step the TAMER agent (``DPAgent.java:349``)
  and the next overwrites its press list (line 348);
* continuing (``DPForceContAgent``): those made while the move is on screen before
  ``agent_end``: ``endHelper`` moves them out of the press list and clears it
  (``GeneralAgent.java:708–709``), they are never passed on (``DPForceContAgent.java:52–65``)
  and ``stepStartHelper`` overwrites them (``GeneralAgent.java:650``).

The papers do not mention it. ``"full"`` credits every press by the delay rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

from scipy.special import gammainc

from agent.stored import credit_snapshot

UNIFORM_DELAY_S = (0.15, 0.40)
"""The papers' and the authors' code's reaction delays, seconds (creditDelay 0.15, windowSize
0.25): the default credit window."""
GAMMA_DELAY_SHAPE = 2.0
GAMMA_DELAY_SCALE_S = 0.28
"""002's reaction-delay density, Gamma(2.0, 0.28) seconds (its Figure 2)."""
GAMMA_DELAY_TRUNCATE_S = 1.2


class DelayDistribution(Protocol):
    """Distribution of the delay between the event a trainer reacts to and the key press."""

    @property
    def name(self) -> str: ...

    @property
    def max_delay(self) -> float: ...

    def cdf(self, delay: float) -> float: ...

    def to_dict(self) -> dict[str, float | str]: ...


@dataclass(frozen=True)
class UniformDelay:
    """Uniform(low, high): the papers' and the authors' code's model (default 0.15–0.40 s)."""

    low: float = UNIFORM_DELAY_S[0]
    high: float = UNIFORM_DELAY_S[1]
    name: str = "uniform"

    def __post_init__(self) -> None:
        if not 0 <= self.low < self.high:
            raise ValueError("uniform delay needs 0 <= low < high")

    @property
    def max_delay(self) -> float:
        return self.high

    def cdf(self, delay: float) -> float:
        return min(max((delay - self.low) / (self.high - self.low), 0.0), 1.0)

    def to_dict(self) -> dict[str, float | str]:
        return {"name": self.name, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class GammaDelay:
    """Gamma(shape, scale) truncated at ``max_delay`` and renormalised (002 proposes 2.0, 0.28).

    The Gamma density has no upper bound; truncating it lets steps finish (by default 1.2 s
    after the next step is shown, keeping 96.6% of the untruncated mass).
    """

    shape: float = GAMMA_DELAY_SHAPE
    scale: float = GAMMA_DELAY_SCALE_S
    truncate_at: float = GAMMA_DELAY_TRUNCATE_S
    name: str = "gamma"

    def __post_init__(self) -> None:
        if self.shape <= 0 or self.scale <= 0 or self.truncate_at <= 0:
            raise ValueError("gamma delay needs positive shape, scale and truncation")

    @property
    def max_delay(self) -> float:
        return self.truncate_at

    def cdf(self, delay: float) -> float:
        if delay <= 0:
            return 0.0
        d = min(delay, self.truncate_at)
        total = float(gammainc(self.shape, self.truncate_at / self.scale))
        return float(gammainc(self.shape, d / self.scale)) / total

    def to_dict(self) -> dict[str, float | str]:
        return {
            "name": self.name,
            "shape": self.shape,
            "scale": self.scale,
            "truncate_at": self.truncate_at,
        }


DelayName = Literal["uniform", "gamma"]


def delay_from_dict(data: dict[str, float | str]) -> DelayDistribution:
    name = data.get("name", "uniform")
    params = {k: float(v) for k, v in data.items() if k != "name"}
    if name == "uniform":
        return UniformDelay(low=params["low"], high=params["high"])
    if name == "gamma":
        return GammaDelay(
            shape=params["shape"], scale=params["scale"], truncate_at=params["truncate_at"]
        )
    raise ValueError(f"unknown delay distribution {name!r}; use 'uniform' or 'gamma'")


def interval_credit(delay: DelayDistribution, press_time: float, start: float, end: float) -> float:
    """Share of a press at ``press_time`` that falls on a step on screen during [start, end)."""
    if end <= start:
        return 0.0
    return delay.cdf(press_time - start) - delay.cdf(press_time - end)


@dataclass
class Press:
    seq: int
    value: float
    time: float
    step_on_screen: int


@dataclass
class PendingStep:
    step: int
    state: int
    action: int
    shown_at: float | None = None
    ends_episode: bool = False
    """The move goes into the water or the pit."""


@dataclass(frozen=True)
class EpisodeEndLoss:
    """When the released code lost the presses around a move that ends an episode (see the
    module's docstring), on the participant's clock: the ``agent_end`` tick comes
    ``end_tick_s`` (one step period) after the move is shown."""

    episodic: bool
    end_tick_s: float

    def window(self, shown_at: float, next_shown_at: float | None) -> tuple[float, float]:
        """[from, until) of the presses lost for a move shown at ``shown_at``."""
        end_tick = shown_at + self.end_tick_s
        if not self.episodic:
            return shown_at, end_tick
        return end_tick, math.inf if next_shown_at is None else next_shown_at

    def to_dict(self) -> dict[str, object]:
        return {"episodic": self.episodic, "end_tick_s": self.end_tick_s}


@dataclass(frozen=True)
class FinishedStep:
    """A training sample: the step's (state, action), its label and who contributed."""

    step: int
    state: int
    action: int
    label: float
    start: float | None
    end: float | None
    credits: tuple[tuple[int, float], ...]  # (press seq, credit share), non-zero only


@dataclass
class CreditAssigner:
    """Holds unfinished steps and unspent presses; turns them into finished samples."""

    delay: DelayDistribution = field(default_factory=UniformDelay)
    steps: list[PendingStep] = field(default_factory=list)
    presses: list[Press] = field(default_factory=list)
    clock: float = -math.inf
    last_finished_step: int = -1
    finished_until: float = -math.inf
    episode_end_loss: EpisodeEndLoss | None = None
    """Presses lost around a move that ends an episode, as in the released code; ``None``:
    none lost."""

    def add_step(self, step: int, state: int, action: int, ends_episode: bool = False) -> None:
        if step != self.last_finished_step + 1 + len(self.steps):
            raise ValueError(f"step {step} registered out of order")
        self.steps.append(PendingStep(step, state, action, ends_episode=ends_episode))

    def step_shown(self, step: int, time: float) -> None:
        for pending in self.steps:
            if pending.step == step:
                if pending.shown_at is None:
                    pending.shown_at = time
                    self.advance_clock(time)
                return
        if step > self.last_finished_step:
            raise ValueError(f"step {step} has not been taken")
        # A report for a finished step (e.g. a resent message) changes nothing.

    def add_press(self, press: Press) -> None:
        self.presses.append(press)
        self.advance_clock(press.time)

    def too_late(self, time: float) -> bool:
        """Whether a press at ``time`` comes after a step it could have credited finished."""
        return time - self.delay.max_delay < self.finished_until

    def advance_clock(self, time: float | None) -> None:
        if time is not None and time > self.clock:
            self.clock = time

    def _interval(self, i: int) -> tuple[float | None, float | None]:
        """[start, end) of ``self.steps[i]``; a step never reported shown has zero length."""
        end = next((s.shown_at for s in self.steps[i + 1 :] if s.shown_at is not None), None)
        start = self.steps[i].shown_at
        if start is None:
            start = end
        return start, end

    def finish_ready(self) -> list[FinishedStep]:
        """Finish every leading step that no press can still credit."""
        done: list[FinishedStep] = []
        while self.steps:
            start, end = self._interval(0)
            if end is None or self.clock < end + self.delay.max_delay:
                break
            done.append(self._finish_first(start, end))
        self._drop_spent_presses()
        return done

    def finish_all(self, end_time: float | None) -> list[FinishedStep]:
        """At the end of a run: the last step stays on screen until ``end_time``."""
        done: list[FinishedStep] = []
        while self.steps:
            start, end = self._interval(0)
            if end is None:
                end = end_time if end_time is not None else start
            done.append(self._finish_first(start, end))
        self.presses.clear()
        return done

    def _lost_windows(self) -> list[tuple[float, float]]:
        """The windows of lost presses of the pending steps. Every press a pending step can
        still be credited by falls in a window of a pending step, or in none: a step's
        window closes before its successor can be finished."""
        loss = self.episode_end_loss
        if loss is None:
            return []
        windows = []
        for i, pending in enumerate(self.steps):
            if pending.ends_episode and pending.shown_at is not None:
                windows.append(loss.window(pending.shown_at, self._interval(i)[1]))
        return windows

    def _finish_first(self, start: float | None, end: float | None) -> FinishedStep:
        lost = self._lost_windows()
        pending = self.steps.pop(0)
        credits: list[tuple[int, float]] = []
        label = 0.0
        if start is not None and end is not None:
            for press in self.presses:
                if lost and any(low <= press.time < high for low, high in lost):
                    continue
                share = interval_credit(self.delay, press.time, start, end)
                if share > 0.0:
                    credits.append((press.seq, share))
                    label += share * press.value
            self.finished_until = end
        self.last_finished_step = pending.step
        return FinishedStep(
            pending.step, pending.state, pending.action, label, start, end, tuple(credits)
        )

    def _drop_spent_presses(self) -> None:
        """A press whose whole delay window lies in finished time can credit nothing more."""
        horizon = self.finished_until
        self.presses = [p for p in self.presses if p.time > horizon]

    def to_dict(self) -> dict[str, object]:
        loss = self.episode_end_loss
        return {
            "delay": self.delay.to_dict(),
            "steps": [[s.step, s.state, s.action, s.shown_at, s.ends_episode] for s in self.steps],
            "presses": [[p.seq, p.value, p.time, p.step_on_screen] for p in self.presses],
            "clock": None if self.clock == -math.inf else self.clock,
            "last_finished_step": self.last_finished_step,
            "finished_until": None if self.finished_until == -math.inf else self.finished_until,
            "episode_end_loss": None if loss is None else loss.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> CreditAssigner:
        data = credit_snapshot(data)
        delay_data = data["delay"]
        steps = data["steps"]
        presses = data["presses"]
        assert (
            isinstance(delay_data, dict) and isinstance(steps, list) and isinstance(presses, list)
        )
        clock = data["clock"]
        until = data["finished_until"]
        last = data["last_finished_step"]
        assert isinstance(last, int)
        loss = data["episode_end_loss"]
        return cls(
            delay=delay_from_dict(delay_data),
            steps=[
                PendingStep(int(s[0]), int(s[1]), int(s[2]), s[3], bool(s[4:5] and s[4]))
                for s in steps
            ],
            presses=[Press(int(p[0]), float(p[1]), float(p[2]), int(p[3])) for p in presses],
            clock=-math.inf if clock is None else float(clock),  # type: ignore[arg-type]
            last_finished_step=last,
            finished_until=-math.inf if until is None else float(until),  # type: ignore[arg-type]
            episode_end_loss=None if not isinstance(loss, dict) else EpisodeEndLoss(**loss),
        )
