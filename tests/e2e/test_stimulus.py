"""One stimulus in every engine: the robot is painted in its new cell in the very frame whose
time the page reports as the step's ``shown_time`` (docs/protocol.md, "What a step's shown
time is"), measured frame by frame in Chromium, Firefox and WebKitGTK."""

from __future__ import annotations

import pytest

from kermitbot.harness.engines import ENGINES, open_page
from kermitbot.harness.journeys import (
    FRAME_PROBE,
    FRAMES,
    begin_practice_training,
    first_seen_in_new_cell,
    run_end_shown,
    train_to_move,
)
from kermitbot.study.models import Step
from tests.e2e.study_server import StudyServer, practice_steps, training_steps

pytestmark = pytest.mark.browser


@pytest.mark.parametrize("engine", ENGINES)
def test_the_robot_is_seen_in_its_new_cell_in_the_frame_of_its_shown_time(
    server: StudyServer, engine: str
) -> None:
    with open_page(engine) as page:
        token = begin_practice_training(
            page, f"{server.base}/study/e2e?PROLIFIC_PID=frames-{engine}", FRAME_PROBE
        )
        # practice and training on the same page, with a trainer who makes the robot move
        train_to_move(page, lambda: page.text("#overlay-title") == "Training", every_ms=200)
        page.click("#start")
        train_to_move(page, lambda: run_end_shown(page), every_ms=200)
        frames = page.evaluate(FRAMES)
        assert page.errors() == []
    columns = (Step.index, Step.shown_time, Step.x, Step.y, Step.next_x, Step.next_y)
    steps = [
        *practice_steps(server.database_url, token, *columns),
        *training_steps(server.database_url, token, *columns),
    ]
    seen = first_seen_in_new_cell(frames, [s for s in steps if s[1] is not None])
    assert len(seen) >= 2, f"{engine}: too few moves that leave their cell ({steps})"
    # every move: not one frame later, and not an animation that reaches the cell frames later
    assert [s.late_s for s in seen] == [0.0] * len(seen), seen
