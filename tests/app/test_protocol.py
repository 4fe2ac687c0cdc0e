from __future__ import annotations

import pytest

from app.live.protocol import PressMsg, ProtocolError, ShownMsg, parse_client_message


def test_valid_messages_parse_and_integer_times_are_accepted() -> None:
    msg = parse_client_message(
        '{"v":3,"type":"press","seq":3,"value":-1,"key":"z","t":1700000000,"step":4}', 4096
    )
    assert isinstance(msg, PressMsg) and msg.value == -1 and msg.t == 1700000000
    shown = parse_client_message('{"type":"shown","step":0,"t":1.5}', 4096)
    assert isinstance(shown, ShownMsg) and shown.clock is None
    held = parse_client_message('{"v":3,"type":"shown","step":0,"t":1.5,"clock":1.9}', 4096)
    assert isinstance(held, ShownMsg) and held.clock == 1.9


@pytest.mark.parametrize(
    ("raw", "code"),
    [
        ("not json", "bad-json"),
        ("[1, 2]", "bad-message"),
        ('{"type":"teleport"}', "invalid"),
        ('{"type":"press","seq":1,"value":5,"key":"/","t":1,"step":0}', "invalid"),
        ('{"type":"press","seq":"1","value":1,"key":"/","t":1,"step":0}', "invalid"),
        ('{"type":"shown","step":-3,"t":1}', "invalid"),
        ('{"type":"shown","step":1,"t":1,"extra":true}', "invalid"),
        ('{"type":"shown","step":1,"t":1,"clock":"soon"}', "invalid"),
        ('{"type":"ping","id":1,"t":NaN}', "bad-json"),  # NaN is not JSON
        ('{"type":"ping","id":1,"t":1e999}', "bad-json"),  # nor is infinity
        ('{"type":"ready"' + " " * 5000 + "}", "too-large"),
        # a page loaded before protocol 2, whose presses were "feedback"
        ('{"v":1,"type":"feedback","seq":1,"value":1,"key":"/","t":1,"step":0}', "old-page"),
        ('{"v":"3","type":"ready"}', "old-page"),
        # a page loaded before protocol 3, which sends a clock report of its own each step
        ('{"v":2,"type":"shown","step":0,"t":1}', "old-page"),
    ],
)
def test_bad_messages_are_refused_with_a_code(raw: str, code: str) -> None:
    with pytest.raises(ProtocolError) as error:
        parse_client_message(raw, 4096)
    assert error.value.code == code


def test_a_runs_phase_is_a_live_stage() -> None:
    from typing import get_args

    from app.flow import LIVE_STAGES
    from app.live.protocol import Phase

    assert get_args(Phase) == LIVE_STAGES
