"""A participant's way through the study and what a test watches on the way, written once for
every engine of :mod:`kermitbot.harness.engines`."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from kermitbot.harness.engines import EnginePage

# a lap of the driving practice's Loop-Maze, from the start to the water
ARROWS = ["ArrowLeft"] * 4 + ["ArrowDown"] * 5 + ["ArrowRight"] * 5 + ["ArrowUp"] * 5


def consent_and_read_the_instructions(page: EnginePage) -> None:
    """From the consent page to the task page, as a participant who agrees and reads on."""
    page.check("input[name=agree]")
    page.click("button[type=submit]")
    page.wait_for_visible("#next")
    for _ in range(3):
        page.click("#next")
    page.click("#begin")


def drive_to_the_water_twice(page: EnginePage, wait_between_ms: int = 140) -> None:
    """The driving practice (the page ignores moves closer than 120 ms)."""
    for _ in range(2):
        for key in ARROWS:
            page.press(key)
            page.wait(wait_between_ms)


def begin_practice_training(page: EnginePage, link: str, *probes: str) -> str:
    """From a study link to a running practice training; returns the participant's token.
    Each of ``probes`` (a JavaScript function) is run in the task page once it has loaded."""
    page.goto(link)
    token = page.url.rsplit("/", 1)[-1]
    consent_and_read_the_instructions(page)
    page.wait_for_text("#overlay-title", "Driving practice")
    for probe in probes:
        page.evaluate(probe)
    page.click("#start")
    page.wait_for_text("#connection", "connected")
    drive_to_the_water_twice(page)
    page.wait_for_text("#overlay-title", "Practice training")
    page.click("#start")
    return token


def start_and_wait_for_the_first_step(page: EnginePage) -> None:
    """Press Start on a phase's instructions and wait until its first step is drawn (the page
    takes presses from then on): the count of steps left goes down."""
    before = page.text("#counts")
    page.click("#start")
    page.wait_until(lambda: page.text("#counts") != before, "no step was drawn")


def train_to_move(page: EnginePage, until: Callable[[], bool], every_ms: int = 600) -> int:
    """A trainer who rewards a move and punishes a bump (so that the robot soon keeps moving),
    pressing every ``every_ms`` until ``until()``; returns how many keys were pressed."""
    presses = 0
    cell = page.attribute("#robot", "data-cell")
    while not until():
        now = page.attribute("#robot", "data-cell")
        page.press("/" if now != cell else "z")
        cell = now
        presses += 1
        page.wait(every_ms)
        assert presses < 1000, "the run never ended"
    return presses


def run_end_shown(page: EnginePage) -> bool:
    """The page shows a run's end ("Well done!"): after training it goes to the survey 1.2 s
    later, taking what the page's probes gathered with it."""
    return page.text("#overlay-title") == "Well done!" and page.visible("#overlay")


# the page's record of what it sent (every training press, by its sequence number), kept in
# the tab's session storage so that the survey page can still read it
SENT_PRESSES = "() => JSON.parse(sessionStorage.getItem('sentPresses') || '[]')"
RECORD_SENT = """() => {
  const send = WebSocket.prototype.send;
  WebSocket.prototype.send = function (data) {
    const message = JSON.parse(data);
    if (message.type === "press" && message.phase === "training") {
      const sent = JSON.parse(sessionStorage.getItem("sentPresses") || "[]");
      sessionStorage.setItem("sentPresses", JSON.stringify([...sent, message.seq]));
    }
    return send.call(this, data);
  };
}"""

# Where the robot is drawn in each frame, and when: the last sample of a frame is what that
# frame paints. The page's own animation-frame callbacks are wrapped so that a frame is also
# sampled after they have drawn it (a frame that moves the robot is sampled once before the
# move and once after). A sample is [participant time of the frame, x, y] with x, y the cell
# under the centre of the robot as rendered (transitions and transforms included).
FRAME_PROBE = """() => {
  window.__frames = [];
  const raf = window.requestAnimationFrame.bind(window);
  const sample = (frameTime) => {
    const robot = document.getElementById("robot");
    if (!robot || !robot.ownerSVGElement) return;
    const svg = robot.ownerSVGElement;
    const box = robot.getBoundingClientRect();
    const area = svg.getBoundingClientRect();
    const view = svg.viewBox.baseVal;
    const x = ((box.left + box.right) / 2 - area.left) * (view.width / area.width) + view.x;
    const y = ((box.top + box.bottom) / 2 - area.top) * (view.height / area.height) + view.y;
    const t = (performance.timeOrigin + frameTime) / 1000;
    window.__frames.push([t, Math.floor(x / 100), Math.floor(y / 100)]);
  };
  window.requestAnimationFrame = (callback) => raf((frameTime) => {
    callback(frameTime);
    sample(frameTime);
  });
  const every = (frameTime) => { sample(frameTime); raf(every); };
  raf(every);
}"""
FRAMES = "() => window.__frames || []"


@dataclass(frozen=True)
class Seen:
    step: int
    shown_time: float
    first_seen: float | None
    """The time of the first frame that painted the robot in the step's new cell."""
    frame_period: float

    @property
    def late_s(self) -> float | None:
        return None if self.first_seen is None else self.first_seen - self.shown_time

    @property
    def late_frames(self) -> float | None:
        late = self.late_s
        return None if late is None else late / self.frame_period


def frame_period(frames: Sequence[Sequence[Any]]) -> float:
    """The median interval between the distinct frames sampled."""
    times = sorted({float(f[0]) for f in frames})
    gaps = sorted(b - a for a, b in itertools.pairwise(times))
    return gaps[len(gaps) // 2] if gaps else float("nan")


def first_seen_in_new_cell(
    frames: Sequence[Sequence[Any]], steps: Sequence[tuple[int, float, int, int, int, int]]
) -> list[Seen]:
    """For each move (``steps``: index, shown time, x, y, next x, next y, as stored) that left
    its cell, the first painted frame at or after its shown time with the robot in the new
    cell. A frame's paint is its last sample."""
    painted: dict[float, tuple[int, int]] = {}
    for t, x, y in frames:
        painted[float(t)] = (int(x), int(y))
    times = sorted(painted)
    period = frame_period(frames)
    seen = []
    for index, shown, x, y, next_x, next_y in steps:
        if (x, y) == (next_x, next_y):
            continue  # a bump: nothing moves
        first = next(
            (t for t in times if t >= shown - 1e-6 and painted[t] == (next_x, next_y)), None
        )
        seen.append(Seen(index, shown, first, period))
    return seen


# From each trainer key's keydown to the end of the frame that first shows its feedback (the
# page sets the feedback in its own keydown listener, which runs before this one; the first
# task after that frame's animation callbacks runs once the frame is rendered): milliseconds.
PRESS_PROBE = """() => {
  window.__feedbackMs = [];
  document.addEventListener("keydown", (event) => {
    if (event.repeat || !document.querySelector("#legend .key.pressed")) return;
    const down = event.timeStamp;
    const rendered = () => window.__feedbackMs.push(performance.now() - down);
    requestAnimationFrame(() => setTimeout(rendered));
  });
}"""
FEEDBACK_MS = "() => window.__feedbackMs || []"
