"""The papers' reported results as data: every success count given agrees with the p-values
the papers printed, and every test names conditions and tests the analysis computes."""

from __future__ import annotations

import pytest

from agent.presets import get_preset
from analysis.papers import PAPER_RESULTS
from tests.analysis.by_hand import fisher_by_hand


def counts(preset: str, name: str) -> tuple[int, int]:
    condition = PAPER_RESULTS[preset].condition(name)
    assert condition.successes is not None
    return condition.successes, condition.analysed


@pytest.mark.parametrize(
    ("preset", "a", "b", "printed"),
    [
        ("episodic-discount", "gamma-0", "gamma-1", 0.0006),
        ("episodic-discount", "gamma-0", "gamma-0.9", 0.0325),
        ("episodic-discount", "gamma-0", "gamma-0.7", 0.4444),
        ("continuing-task", "gamma-0.99", "gamma-1", 0.0574),
        ("failure-state", "VI-cont", "aVI-cont", 0.2635),
        ("failure-state", "VI-epis", "aVI-epis", 0.0365),
        ("failure-state", "aVI-cont", "aVI-epis", 0.4401),
    ],
)
def test_success_counts_reproduce_the_printed_fisher_p_values(
    preset: str, a: str, b: str, printed: float
) -> None:
    (x, n1), (y, n2) = counts(preset, a), counts(preset, b)
    assert round(fisher_by_hand(x, n1, y, n2), 4) == printed


def test_failure_state_vi_epis_count_is_below_the_printed_bound() -> None:
    (x, n1), (y, n2) = counts("failure-state", "VI-cont"), counts("failure-state", "VI-epis")
    assert fisher_by_hand(x, n1, y, n2) < 0.0001


def test_every_paper_test_names_the_presets_conditions() -> None:
    for preset, results in PAPER_RESULTS.items():
        names = {c.name for c in get_preset(preset).conditions}
        assert {c.name for c in results.conditions} == names
        for test in results.tests:
            assert set(test.groups) <= names, (preset, test)
            assert (test.better is None) != (test.rho_sign is None), test
            assert test.better is None or test.better in test.groups
            assert 0 < test.p <= 1
