"""The Python protocol client speaks the server's own protocol."""

from __future__ import annotations

import typing

import orjson
import pytest
from pydantic import BaseModel

from app.live.protocol import (
    ClientMessage,
    CloseCode,
    PingMsg,
    PressMsg,
    ShownMsg,
    parse_client_message,
)
from kermitbot.clients import protocol as client
from kermitbot.clients.protocol import Inbox, Outbox

BUILT = [
    client.ready(),
    client.move("left"),
    client.shown(3, 12.5, "training"),
    client.press(7, -1, 13.0, 3, "practice"),
    client.press(8, 1, 13.2, 3, "practice", repeat=True),
    client.clock(14.0, "training"),
    client.stopped(15.0, "training"),
    client.ping(1, 16.0, rtt_ms=42.0),
    client.visibility(True, 17.0),
    client.focus(False, 18.0, "training"),
    client.other_key("/", "Digit7", 18.5, "training"),
    client.display(16.7, 300, "practice"),
]


@pytest.mark.parametrize("message", BUILT, ids=lambda m: str(m["type"]))
def test_every_message_is_valid_by_the_servers_models(message: dict[str, object]) -> None:
    parsed = parse_client_message(orjson.dumps(message), max_bytes=4096)
    assert parsed.type == message["type"]


def test_every_client_message_can_be_built() -> None:
    kinds = {typing.get_args(m.model_fields["type"].annotation)[0] for m in _models()}
    assert kinds == {m["type"] for m in BUILT}


def _models() -> tuple[type[BaseModel], ...]:
    union = typing.get_args(ClientMessage)[0]  # Annotated[Union[...], discriminator]
    return typing.get_args(union)


def test_the_fields_are_the_ones_named() -> None:
    press = parse_client_message(orjson.dumps(client.press(7, -1, 13.0, 3, "practice")), 4096)
    assert isinstance(press, PressMsg)
    assert (press.seq, press.value, press.key, press.t, press.step, press.phase) == (
        7,
        -1,
        "z",
        13.0,
        3,
        "practice",
    )
    assert not press.repeat
    shown = parse_client_message(orjson.dumps(client.shown(3, 12.5, "training")), 4096)
    assert isinstance(shown, ShownMsg) and (shown.step, shown.t) == (3, 12.5)
    ping = parse_client_message(orjson.dumps(client.ping(1, 16.0, rtt_ms=42.0)), 4096)
    assert isinstance(ping, PingMsg) and ping.rtt_ms == 42.0


def test_the_inbox_keeps_acknowledgements_errors_and_stops() -> None:
    inbox = Inbox()
    inbox.take({"type": "ack", "seq": 4})
    inbox.take({"type": "step", "acks": [{"shown": 2, "phase": "training"}]})
    inbox.take({"type": "ack", "acks": [{"shown": 3, "phase": "training"}]})
    inbox.take({"type": "error", "code": "saving"})
    inbox.take({"type": "stop", "phase": "training"})
    assert inbox.acked == {4}
    assert inbox.shown_acked == {("training", 2), ("training", 3)}
    assert [e["code"] for e in inbox.errors] == ["saving"]
    assert [s["phase"] for s in inbox.stops] == ["training"]


def test_the_outbox_keeps_reports_until_acknowledged() -> None:
    outbox = Outbox()
    outbox.put(client.shown(2, 1.0, "training"))
    outbox.put(client.press(5, 1, 1.2, 2, "training"))
    outbox.put(client.shown(2, 1.0, "training"))  # sent again: one copy kept
    outbox.put(client.stopped(3.0, "training"))
    assert [m["type"] for m in outbox] == ["shown", "press", "stopped"]
    outbox.take({"type": "ack", "seq": 5})
    outbox.take({"type": "step", "acks": [{"shown": 2, "phase": "training"}]})
    assert [m["type"] for m in outbox] == ["stopped"]
    assert outbox.acknowledged == {"press:5", "shown:training:2"}
    outbox.run_ended("training")
    assert len(outbox) == 0
    with pytest.raises(ValueError, match="not kept"):
        outbox.put(client.clock(1.0, "training"))


def test_a_client_reconnects_unless_the_close_is_final() -> None:
    assert client.reconnects_after(1006) and client.reconnects_after(CloseCode.ELSEWHERE)
    assert not client.reconnects_after(CloseCode.REPLACED)
    assert not client.reconnects_after(CloseCode.ABANDONED)


def test_the_task_of_a_shown_map_is_the_task_itself() -> None:
    """A client knows an experimenter's map only from the hello: the task it rebuilds from
    what is shown moves as the server's does."""
    import numpy as np

    from agent.gridworld import TaskSpec, make_task
    from app.live.protocol import grid_description
    from kermitbot.clients.protocol import task_shown

    own = "+---+---+---+\n| S   .   G |\n+   +---+   +\n| .   F   . |\n+---+---+---+\n"
    for spec in (TaskSpec(pit=True), TaskSpec(map_name="corridor", map_text=own, pit=True)):
        served = make_task(spec)
        rebuilt = task_shown(grid_description(served.grid, True))
        assert rebuilt.cells == served.cells and rebuilt.start == served.start
        np.testing.assert_array_equal(rebuilt.env_next, served.env_next)
        assert rebuilt.pit == served.pit and rebuilt.goal == served.goal
