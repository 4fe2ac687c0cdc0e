from __future__ import annotations

import pytest

from analysis.tables import markdown_table


def test_a_table_is_a_header_a_rule_and_a_line_a_row() -> None:
    assert markdown_table(["a", "b"], [[1, "x"], [2.5, None]]) == [
        "| a | b |",
        "|---|---|",
        "| 1 | x |",
        "| 2.5 | None |",
    ]


def test_a_row_of_the_wrong_width_is_refused() -> None:
    with pytest.raises(ValueError, match="2 columns"):
        markdown_table(["a", "b"], [[1]])
