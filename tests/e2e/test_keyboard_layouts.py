"""A real German keyboard layout in a real Firefox window and a real WebKitGTK one (an Xvnc
display with ``setxkbmap de``, keys typed with ``xdotool``): the page learns what the trainer
keys type there, answers the keys labelled "/" and "z" on a US keyboard (Shift+7 and the key
labelled Z, which Firefox would otherwise take for Quick Find and the find bar's input)
without crediting them, and, when the browser's find bar (Ctrl+F) takes the keyboard, pauses
the run until the participant clicks the task again. (Chromium's layout map is tested in
test_keys_and_devices.py.)"""

from __future__ import annotations

import shutil

import pytest
from sqlalchemy import select

from kermitbot.harness.engines import EnginePage, FirefoxPage, WebKitPage, missing, x_display
from kermitbot.harness.journeys import begin_practice_training, start_and_wait_for_the_first_step
from kermitbot.harness.xkeyboard import XKeyboard
from kermitbot.study.database import Database
from kermitbot.study.models import Press, Run, SessionEvent, Step
from tests.e2e.study_server import StudyServer

pytestmark = pytest.mark.browser

# a spot on the page away from any control: a click there gives the window the keyboard
BLANK = (30, 700)


@pytest.mark.parametrize("engine", ["firefox", "webkit"])
def test_a_german_keyboard_and_a_find_bar_that_takes_the_keyboard(
    server: StudyServer, engine: str
) -> None:
    assert missing(engine) is None
    for tool in ("Xvnc", "setxkbmap", "xdotool"):
        assert shutil.which(tool), f"{tool} is missing (scripts/test installs it)"
    with x_display("Xvnc") as display:
        keyboard = XKeyboard(display)
        keyboard.set_layout("de")
        page: EnginePage = FirefoxPage(display) if engine == "firefox" else WebKitPage(display)
        try:
            page.goto(f"{server.base}/study/e2e?PROLIFIC_PID=de-keys-{engine}")
            keyboard.click(*BLANK)
            assert page.evaluate("() => document.hasFocus()")
            begin_practice_training(page, page.url)
            page.wait_for_text("#overlay-title", "Training")
            start_and_wait_for_the_first_step(page)
            assert page.evaluate("() => document.hasFocus()")
            # the US labels "/" and "z" first (Shift+7 and KeyY here), then the physical keys
            keyboard.press("slash")
            page.wait_for_text(
                "#key-hint",
                "Your keyboard types / with another key. "
                "To reward, press the key to the left of the right Shift key.",
            )
            keyboard.press("minus", "z")
            page.wait_for_text("#legend .reward kbd", "-")
            page.wait_for_text(
                "#key-hint",
                "Your keyboard types z with another key. "
                "To punish, press the first letter key of the bottom row.",
            )
            keyboard.press("y")
            page.wait_for_text("#legend .punish kbd", "y")
            assert page.evaluate("() => document.hasFocus()"), "a key took the keyboard away"

            # the find bar takes the keyboard: the run pauses and says how to go on
            keyboard.press("ctrl+f")
            page.wait_for_text("#overlay-title", "Paused")
            assert "Click here to go on" in (page.text("#overlay-text") or "")
            page.wait(500)  # a step sent before the server heard of it is drawn meanwhile
            paused_at = page.attribute("#robot", "data-cell"), page.text("#counts")
            page.wait(1200)  # nearly five steps' time at 250 ms
            assert (page.attribute("#robot", "data-cell"), page.text("#counts")) == paused_at
            keyboard.press("minus")  # typed into the find bar, not a press
            keyboard.click(*BLANK)
            page.wait_until(lambda: not page.visible("#overlay"), "the run never resumed")
            page.wait_until(lambda: page.shows("textarea[name=strategy]"), "training never ended")
            assert page.errors() == []
        finally:
            page.close()

    db = Database(server.database_url)
    with db.session() as session:
        training = session.scalar(select(Run).where(Run.phase == "training"))
        assert training is not None and training.end_reason == "steps"
        presses = session.scalars(select(Press).where(Press.run_id == training.id)).all()
        assert [(p.key, p.code, p.value) for p in presses] == [
            ("-", "Slash", 1.0),
            ("y", "KeyZ", -1.0),
        ]
        events = session.scalars(select(SessionEvent).order_by(SessionEvent.id)).all()
        others = [(e.detail["key"], e.detail["code"]) for e in events if e.kind == "other-key"]
        assert others == [("/", "Digit7"), ("z", "KeyY")]
        lost = [e for e in events if e.kind == "focus-lost"]
        back = [e for e in events if e.kind == "focus-back"]
        assert len(lost) == 1 and len(back) == 1 and lost[0].run_id == training.id
        assert lost[0].participant_time is not None and back[0].participant_time is not None
        assert 1.0 < back[0].participant_time - lost[0].participant_time < 20
        assert any(e.kind == "pause" and e.detail.get("reason") == "unfocused" for e in events)
        # no step was sent while the page had no keyboard
        steps = session.scalars(select(Step).where(Step.run_id == training.id)).all()
        assert not [s for s in steps if lost[0].server_time < s.server_time < back[0].server_time]
    db.dispose()
