"""Tests between conditions of two experiments: 000's comparisons across its experiments
(``analysis.papers.CROSS_EXPERIMENT_TESTS``), run on whichever of them two experiments'
presets allow."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from agent.presets import AnalysisWindow
from analysis.data import Tables
from analysis.metrics import ParticipantMetrics, participant_metrics, window_for
from analysis.papers import CROSS_EXPERIMENT_TESTS, CrossExperimentTest
from analysis.report import estimate_text, methods_line, p_text
from analysis.stats import TestResult, fisher_exact, holm
from analysis.tables import markdown_table


@dataclass
class Comparison:
    declared: CrossExperimentTest
    result: TestResult

    def to_dict(self) -> dict[str, Any]:
        d = self.declared
        return {
            **self.result.to_dict(),
            "paper": {
                "p": d.p,
                "better": self.result.groups[0 if d.better == "first" else 1],
                "source": d.source,
                "reconstruction": d.reconstruction,
            },
        }


def window_of(tables: Tables, test: CrossExperimentTest) -> AnalysisWindow:
    if test.own_windows:
        own = window_for(tables.experiment.get("preset"), tables["conditions"])
        return replace(own, threshold=test.threshold, also=())
    return AnalysisWindow(test.threshold)


def analysed_in(
    tables: Tables, condition: str, window: AnalysisWindow, include_simulated: bool
) -> list[ParticipantMetrics]:
    metrics = participant_metrics(tables, window, include_simulated)
    return [m for m in metrics if m.excluded is None and m.condition == condition]


def applicable(first: Tables, second: Tables) -> list[tuple[CrossExperimentTest, Tables, Tables]]:
    """The declared tests these two experiments' presets allow, each with its experiments in
    the declared order."""
    presets = (first.experiment.get("preset"), second.experiment.get("preset"))
    found = []
    for test in CROSS_EXPERIMENT_TESTS:
        if (test.first[0], test.second[0]) == presets:
            found.append((test, first, second))
        elif (test.second[0], test.first[0]) == presets:
            found.append((test, second, first))
    return found


def compare(first: Tables, second: Tables, include_simulated: bool = False) -> list[Comparison]:
    comparisons = []
    for test, a, b in applicable(first, second):
        x = analysed_in(a, test.first[1], window_of(a, test), include_simulated)
        y = analysed_in(b, test.second[1], window_of(b, test), include_simulated)
        labels = (
            f"{a.experiment['slug']}:{test.first[1]}",
            f"{b.experiment['slug']}:{test.second[1]}",
        )
        hits = (sum(m.success == "full" for m in x), sum(m.success == "full" for m in y))
        result = fisher_exact(test.name, labels, hits, (len(x), len(y)))
        result.family = f"{test.name} across experiments"
        comparisons.append(Comparison(test, result))
    holm([c.result for c in comparisons])
    return comparisons


def markdown(comparisons: list[Comparison], slugs: tuple[str, str]) -> str:
    lines = [
        f"# Across experiments: `{slugs[0]}` and `{slugs[1]}`",
        "",
        "000's comparisons between conditions of different experiments that these two "
        "experiments' presets allow, each in the window 000 used, beside the paper's p.",
        "",
    ]
    if not comparisons:
        lines.append(
            "None applies: 000 compared episodic-discount with continuing-task (γ = 0) and "
            "local-bias with continuing-task (VI-cont with γ = 0.99)."
        )
        return "\n".join(lines) + "\n"
    header = [
        "test", "groups", "successes", "rate difference [95 % CI]", "odds ratio [95 % CI]", "p",
        "paper p", "better", "paper's better", "counts that give the paper's p",
    ]  # fmt: skip
    rows = []
    for c in comparisons:
        r = c.result
        hits = r.details.get("hits", [0, 0])
        diff, odds = r.effects.get("rate_difference"), r.effects.get("odds_ratio")
        rows.append([
            r.name, " vs ".join(r.groups), f"{hits[0]}/{r.n[0]}, {hits[1]}/{r.n[1]}",
            estimate_text(diff.to_dict() if diff else None),
            estimate_text(odds.to_dict() if odds else None),
            r.note or p_text(r.p_value), f"{c.declared.p:.4f}", r.better or "—",
            r.groups[0 if c.declared.better == "first" else 1], c.declared.reconstruction,
        ])  # fmt: skip
    lines += markdown_table(header, rows)
    lines += methods_line([c.result.to_dict() for c in comparisons])
    return "\n".join(lines)
