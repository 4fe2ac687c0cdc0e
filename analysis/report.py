"""Writing the report: results.json, participants.csv, report.md, report.html, figures/."""

from __future__ import annotations

import base64
import csv
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from markdown_it import MarkdownIt

from agent.gridworld import TaskSpec
from analysis import metrics
from analysis.analyze import FAMILIES, Analysis
from analysis.behaviour import EVERY as BEHAVIOUR_EVERY
from analysis.figures import all_figures
from analysis.tables import markdown_table
from analysis.tidy import write_tests_csv

CONVENTIONS = metrics.__doc__ or ""
PARTICIPANT_COLUMNS = (
    "participant_id", "condition", "algorithm", "gamma", "episodic", "simulated", "excluded",
    "run_id", "steps", "window_steps", "episodes_finished", "time_to_first_goal", "reached_goal",
    "success", "positive", "negative", "ratio", "feedback_per_100_steps", "had_optimal_episode",
    "relapses", "pits", "td_updates_per_step", "planning_trajectories_per_step", "positive_circuit", "off_path_successes", "blocked_path",
    "focus_losses", "unfocused_s", "other_keys", "browser", "frame_period_ms", "device_pixel_ratio", "window_width", "window_height", "user_agent",
)  # fmt: skip


def clean(value: Any) -> Any:
    """JSON has no infinity or NaN: write them as the strings "inf" / null."""
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    return value


def behaviour_taught(analysis: Analysis) -> str | None:
    for c in analysis.conditions:
        taught = TaskSpec.from_dict(c["run_spec"]["task"]).behaviour
        if taught is not None:
            return f"{taught.name}: {taught.description}"
    return None


def behaviour_section(data: dict[str, Any]) -> list[str]:
    """The target behaviour's agreement: what goals reached are to the papers' task."""
    lines = [
        "",
        "## Target behaviour",
        "",
        f"Taught: {data['behaviour_taught'].rstrip('.')}. Agreement is the share of the cells the behaviour "
        "judges where the agent's greedy move is the wanted one (a tie counts the share of its "
        f"moves that are wanted), measured every {BEHAVIOUR_EVERY} steps by replaying each "
        "analysed run with its own learner; the figure *behaviour_agreement* shows the mean "
        "curve with a 95 % t-interval.",
        "",
    ]
    rows = []
    for c in data["behaviour"]:
        final = c["final"]
        se = float(np.std(final, ddof=1) / np.sqrt(len(final))) if len(final) > 1 else None
        mean = f"{fmt(float(np.mean(final)), 3)} ± {fmt(se, 3)}"
        rows.append([c["condition"], c["n"], mean, fmt(float(np.median(final)), 3)])
    header = ["condition", "n", "final agreement (mean ± s.e.)", "median"]
    return lines + markdown_table(header, rows)


def results(analysis: Analysis) -> dict[str, Any]:
    experiment = analysis.experiment
    data: dict[str, Any] = clean(
        {
            "experiment": {k: experiment[k] for k in ("slug", "name", "study", "preset", "status")},
            "window": {**asdict(analysis.window), "description": analysis.window.describe()},
            "include_simulated": analysis.include_simulated,
            "conditions": analysis.summary,
            "tests": [t.to_dict() for t in analysis.tests],
            "families": FAMILIES,
            "additional_tests": [t.to_dict() for t in analysis.additional_tests],
            "post_training": analysis.post_training,
            "survival": [asdict(c) for c in analysis.survival],
            "learning_curves": [asdict(c) for c in analysis.learning_curves],
            "behaviour": [asdict(c) for c in analysis.behaviour],
            "behaviour_taught": behaviour_taught(analysis),
            "heat_map_note": analysis.heat_map_note,
            "heat_maps": [
                {
                    "run_id": h.run_id,
                    "stop_step": h.stop_step,
                    "time_to_first_goal": h.time_to_first_goal,
                    "agent_cell": list(h.agent_cell),
                    "vi": {f"{x},{y}": v for (x, y), v in h.vi.items()},
                    "avi": {f"{x},{y}": v for (x, y), v in h.avi.items()},
                }
                for h in analysis.heat_maps
            ],
            "conventions": CONVENTIONS,
        }
    )
    return data


def participant_row(m: Any) -> dict[str, Any]:
    row = {k: getattr(m, k) for k in PARTICIPANT_COLUMNS if hasattr(m, k)}
    row.update(
        {k: m.extra.get(k) for k in ("positive_circuit", "off_path_successes", "blocked_path")}
    )
    return row


def write_participants(analysis: Analysis, path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, PARTICIPANT_COLUMNS)
        writer.writeheader()
        for m in analysis.participants:
            writer.writerow({k: "" if v is None else v for k, v in participant_row(m).items()})


def fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else ("∞" if value > 0 else "−∞")
    return str(value)


def p_text(value: float | None) -> str:
    if value is None:
        return "—"
    return "< 0.0001" if value < 0.0001 else f"{value:.4f}"


def estimate_text(e: dict[str, Any] | None) -> str:
    """An effect (as ``results.json`` holds it) as "value [low, high]"."""
    if not e:
        return "—"
    return f"{fmt(e['value'], 3)} [{fmt(e['low'], 3)}, {fmt(e['high'], 3)}]"


def p_cells(t: dict[str, Any]) -> list[str]:
    """The p and Holm's p cells (a test that was not computed says why in the first)."""
    if t["note"]:
        return [t["note"], "—"]
    return [p_text(t["p_value"]), p_text(t["p_holm"])]


def methods_line(tests: list[dict[str, Any]]) -> list[str]:
    methods = list(dict.fromkeys(t["method"] for t in tests))
    effects = list(
        dict.fromkeys(
            f"{k.replace('_', ' ')}: {e['method']}" for t in tests for k, e in t["effects"].items()
        )
    )
    return ["", "Methods: " + "; ".join(methods + effects) + ".", ""]


def test_tables(tests: list[dict[str, Any]]) -> list[str]:
    """The tests by kind, each statistic in a column of its own."""
    fisher = [t for t in tests if t["name"].startswith("Fisher")]
    mwu = [t for t in tests if t["name"].startswith("MWU")]
    rho = [t for t in tests if t["name"].startswith("Spearman")]
    lines: list[str] = []
    if fisher:
        header = [
            "test",
            "A vs B",
            "successes A, B",
            "rate difference A − B [95 % CI]",
            "odds ratio [95 % CI]",
            "p",
            "p (Holm)",
            "better",
        ]
        rows = []
        for t in fisher:
            hits = t["details"].get("hits", ["—", "—"])
            rows.append([
                t["name"], " vs ".join(t["groups"]), f"{hits[0]}/{t['n'][0]}, {hits[1]}/{t['n'][1]}",
                estimate_text(t["effects"].get("rate_difference")), estimate_text(t["effects"].get("odds_ratio")),
                *p_cells(t), t["better"] or "—",
            ])  # fmt: skip
        lines += [
            "### Fisher's exact tests",
            "",
            *markdown_table(header, rows),
            *methods_line(fisher),
        ]
    if mwu:
        header = [
            "test",
            "A vs B",
            "n A, B",
            "U of A",
            "mean ranks A, B",
            "P(A > B) + ½P(A = B) [95 % CI]",
            "rank-biserial r [95 % CI]",
            "p",
            "p (Holm)",
            "better",
        ]
        rows = []
        for t in mwu:
            ranks = t["details"].get("mean_ranks")
            rows.append([
                t["name"], " vs ".join(t["groups"]), f"{t['n'][0]}, {t['n'][1]}", fmt(t["statistic"]),
                ", ".join(fmt(r, 4) for r in ranks) if ranks else "—",
                estimate_text(t["effects"].get("probability_of_superiority")),
                estimate_text(t["effects"].get("rank_biserial")), *p_cells(t), t["better"] or "—",
            ])  # fmt: skip
        lines += ["### Mann–Whitney U tests", "", *markdown_table(header, rows), *methods_line(mwu)]
    if rho:
        header = ["test", "conditions", "n", "ρ [95 % CI]", "p", "p (Holm)", "sign"]
        rows = [
            [t["name"], ", ".join(t["groups"]), t["n"][0], estimate_text(t["effects"].get("rho")), *p_cells(t), t["better"] or "—"]
            for t in rho
        ]  # fmt: skip
        lines += [
            "### Spearman rank correlations",
            "",
            *markdown_table(header, rows),
            *methods_line(rho),
        ]
    return lines


def pairwise_names(tests: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(t["name"] for t in tests if len(t["groups"]) == 2))


def figure_13_table(data: dict[str, Any]) -> list[str]:
    """Every pair of conditions against every pairwise test, as 000's Figure 13: p, Holm's
    p and the better condition in each cell."""
    tests = [t for t in data["tests"] if len(t["groups"]) == 2]
    names = pairwise_names(tests)
    if not names:
        return []
    pairs = list(dict.fromkeys(tuple(t["groups"]) for t in tests))
    cell = {(tuple(t["groups"]), t["name"]): t for t in tests}
    lines = [
        "## Every pair, every test (as 000 Figure 13)",
        "",
        "Each cell: p (Holm-adjusted p), then the better condition; *n/c*: not computed.",
        "",
    ]
    rows = []
    for pair in pairs:
        row = []
        for name in names:
            t = cell.get((pair, name))
            if t is None or t["p_value"] is None:
                row.append("*n/c*")
            else:
                row.append(
                    f"{p_text(t['p_value'])} ({p_text(t['p_holm'])}), {t['better'] or 'neither'}"
                )
        rows.append([" vs ".join(pair), *row])
    return [*lines, *markdown_table(["pair", *names], rows), ""]


def page_reports_section(analysis: Analysis) -> list[str]:
    """The participants' browsers and displays and their pages' keyboard focus, as their
    pages reported them (``analysis.page_reports``); per participant in participants.csv."""
    trained = [
        m for m in analysis.participants if m.run_id is not None and m.excluded != "simulated"
    ]
    if not any(m.browser or m.focus_losses or m.other_keys for m in trained):
        return []
    rows = []
    for browser in sorted({m.browser or "no report" for m in trained}):
        group = [m for m in trained if (m.browser or "no report") == browser]
        periods = [m.frame_period_ms for m in group if m.frame_period_ms]
        period = float(np.median(periods)) if periods else None
        lost = [m for m in group if m.focus_losses]
        away = float(np.median([m.unfocused_s for m in lost])) if lost else None
        rows.append(
            [
                browser,
                len(group),
                f"{fmt(period, 4)} ms ({fmt(1000 / period, 3)} Hz)" if period else "—",
                f"{len(lost)} of {len(group)}",
                f"{fmt(away, 3)} s" if away is not None else "—",
                sum(m.other_keys for m in group),
            ]
        )
    header = [
        "browser",
        "participants",
        "frame period (median)",
        "lost keyboard focus",
        "time without it (median of those)",
        "other keys pressed",
    ]
    return [
        "",
        "## Browsers, displays and keyboard focus",
        "",
        "As each participant's page reported them during training: the frame period is the "
        "median interval between animation frames (the display's refresh period); a page "
        "without keyboard focus paused the run until the participant clicked it.",
        "",
        *markdown_table(header, rows),
    ]


def markdown(
    analysis: Analysis, data: dict[str, Any], figures: dict[str, list[Path]], folder: Path
) -> str:
    e = data["experiment"]
    lines = [
        f"# Analysis of {e['name']} (`{e['slug']}`)",
        "",
        f"Preset: `{e['preset']}`. Analysis window: {data['window']['description']}; full success means at least "
        f"{data['window']['threshold']} goals. Simulated participants {'included' if analysis.include_simulated else 'excluded'}.",
        *(
            [
                "",
                f"**This experiment teaches a target behaviour** ({data['behaviour_taught']}): "
                "what was taught is measured by the agreement in *Target behaviour* below; the "
                "goals and the papers' tests describe only how often the agent reached the water.",
            ]
            if data["behaviour_taught"]
            else []
        ),
        "",
        "## Participants",
        "",
    ]
    rows: list[list[Any]] = []
    for name, s in data["conditions"].items():
        excluded = ", ".join(f"{k}: {v}" for k, v in s["excluded"].items()) or "0"
        success = s.get("success", {})
        counts = [success.get(k, "—") for k in ("none", "partial", "full")]
        rows.append([name, s["enrolled"], excluded, s["analysed"], *counts])
    header = ["condition", "enrolled", "excluded", "analysed", "none", "partial", "full"]
    lines += markdown_table(header, rows)
    lines += page_reports_section(analysis)
    lines += [
        "",
        "## Time to first goal",
        "",
        "Steps up to the first goal among agents that reached it; the others are censored at "
        "the window's end (and ranked last by MWU Time To Goal).",
        "",
    ]
    rows = [
        [name, t["reached"], t["censored"], fmt(t["mean"]), fmt(t["median"])]
        for name, s in data["conditions"].items()
        if (t := s.get("time_to_first_goal"))
    ]
    lines += markdown_table(["condition", "reached", "censored", "mean", "median"], rows)
    lines += [
        "",
        "## Tests",
        "",
        f"Multiple comparisons: {FAMILIES} Both p-values are shown; the papers reported raw ones.",
        "",
    ]
    lines += test_tables(data["tests"])
    lines += figure_13_table(data)
    lines += [
        "## Additional analysis: survival of time to first goal",
        "",
        "Not one of the papers' tests. Time to first goal as survival data, runs that never "
        "reached the water censored at their window's end: Kaplan–Meier curves (figure "
        "below) and the log-rank test between each pair; z > 0 means the first group reached "
        "the water sooner. Holm's adjustment over these pairs.",
        "",
    ]
    rows = []
    for t in data["additional_tests"]:
        reached = t["details"].get("reached")
        of = f"{', '.join(map(str, reached)) if reached else '—'} of {', '.join(map(str, t['n']))}"
        rows.append(
            [" vs ".join(t["groups"]), of, fmt(t["statistic"]), *p_cells(t), t["better"] or "—"]
        )
    lines += markdown_table(["A vs B", "reached A, B", "z", "p", "p (Holm)", "sooner"], rows)
    lines += [
        "",
        "## Post-training tests",
        "",
    ]
    rows = []
    for name, p in data["post_training"].items():
        tested = p.get("blocked_path_tested", p["qualified"])
        blocked = f"{p['blocked_path_successes']} of {tested}" if tested else "—"
        circuits = f"{p['positive_circuits']} of {p['snapshots']}" if p["snapshots"] else "—"
        off = (
            f"{fmt(p['off_path_success_mean'], 3)} ± {fmt(p['off_path_success_se'], 2)}"
            if p["qualified"]
            else "—"
        )
        rows.append([name, p["snapshots"], p["qualified"], off, blocked, circuits, p["note"] or ""])
    header = [
        "condition",
        "final Ĥ stored",
        "qualified",
        "off-path success (mean ± s.e.)",
        "blocked path",
        "positive circuits",
        "note",
    ]
    lines += markdown_table(header, rows)
    if data["behaviour"]:
        lines += behaviour_section(data)
    lines += ["", "## Figures", ""]
    if analysis.heat_map_note:
        lines += [f"{analysis.heat_map_note[0].upper()}{analysis.heat_map_note[1:]}.", ""]
    for name, paths in figures.items():
        lines.append(f"![{name}]({paths[0].relative_to(folder)})")
        lines.append("")
    lines += ["## Conventions", "", (CONVENTIONS or "").strip(), ""]
    return "\n".join(lines)


STYLE = (
    "body{font:15px/1.45 system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#1a1a1a}"
    "table{border-collapse:collapse;margin:1em 0;font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;vertical-align:top}"
    "th{background:#f2f2f2}img{max-width:100%}code{background:#f3f3f3;padding:0 3px;border-radius:3px}"
)


def html_page(text: str, figures: dict[str, list[Path]], folder: Path) -> str:
    """Self-contained HTML: the Markdown rendered by markdown-it-py (CommonMark and tables,
    raw HTML escaped), each figure embedded as a data URI."""
    embedded = {str(paths[0].relative_to(folder)): paths[0] for paths in figures.values()}
    renderer = MarkdownIt("commonmark", {"html": False}).enable("table")

    def image(self: Any, tokens: Any, index: int, options: Any, env: Any) -> str:
        token = tokens[index]
        png = embedded.get(str(token.attrGet("src")))
        if png is not None:
            token.attrSet(
                "src", "data:image/png;base64," + base64.b64encode(png.read_bytes()).decode()
            )
        return str(self.image(tokens, index, options, env))

    renderer.add_render_rule("image", image)
    body = renderer.render(text)
    return f'<!doctype html><html><head><meta charset="utf-8"><title>Kermitbot analysis</title><style>{STYLE}</style></head><body>{body}</body></html>'


def write_report(analysis: Analysis, folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    data = results(analysis)
    figures = all_figures(analysis, folder / "figures")
    (folder / "results.json").write_text(json.dumps(data, indent=2, default=str), encoding="utf-8")
    write_participants(analysis, folder / "participants.csv")
    write_tests_csv([*analysis.tests, *analysis.additional_tests], folder / "tests.csv")
    text = markdown(analysis, data, figures, folder)
    (folder / "report.md").write_text(text, encoding="utf-8")
    (folder / "report.html").write_text(html_page(text, figures, folder), encoding="utf-8")
    return {
        name: folder / name
        for name in ("report.html", "report.md", "results.json", "participants.csv", "tests.csv")
    }
