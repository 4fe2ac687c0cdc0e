"""One shape for every command: bad input is a one-line message on stderr and exit code 2,
whichever command and whichever kind of mistake."""

from __future__ import annotations

from pathlib import Path

import pytest

from kermitbot.cli.analysis import main as analysis_main
from kermitbot.cli.main import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["map", "check", "no-such-map.txt"], "kermitbot map: [Errno 2] No such file"),
        (
            ["replicate", "--population", "nobody", "--out", "x", "--seeds", "1"],
            "kermitbot replicate: unknown population 'nobody'",
        ),
        (
            ["power", "--preset", "local-bias", "--pair", "VI-cont", "aVI-cont", "--test", "t"],
            "kermitbot power: unknown test 't'",
        ),
    ],
)
def test_a_mistake_is_one_line_on_stderr_and_exit_code_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(message) and captured.err.count("\n") == 1
    assert "Traceback" not in captured.err


def test_the_database_commands_share_the_db_option(
    sqlite_url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["experiment", "create", "one", "--preset", "local-bias", "--db", sqlite_url]
    assert main(argv) == 0
    assert main(argv) == 2  # the same slug again
    assert "kermitbot experiment:" in capsys.readouterr().err
    out = tmp_path / "export"
    export = ["export", "--db", sqlite_url, "--out", str(out), "--experiment"]
    assert analysis_main([*export, "one"]) == 0
    assert analysis_main([*export, "two"]) == 2
    assert "analysis export: no experiment 'two'" in capsys.readouterr().err
