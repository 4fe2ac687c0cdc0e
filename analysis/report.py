"""Writing the report: results.json, participants.csv, report.md, report.html, figures/."""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

from analysis import metrics
from analysis.analyze import Analysis
from analysis.figures import all_figures

CONVENTIONS = metrics.__doc__ or ""
PARTICIPANT_COLUMNS = (
    "participant_id", "condition", "algorithm", "gamma", "episodic", "simulated", "excluded",
    "run_id", "steps", "window_steps", "episodes_finished", "time_to_first_goal", "reached_goal",
    "success", "positive", "negative", "ratio", "feedback_per_100_steps", "had_optimal_episode",
    "relapses", "pits", "td_updates_per_step", "planning_trajectories_per_step", "positive_circuit", "off_path_successes", "blocked_path",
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


def results(analysis: Analysis) -> dict[str, Any]:
    experiment = analysis.experiment
    data: dict[str, Any] = clean(
        {
            "experiment": {k: experiment[k] for k in ("slug", "name", "study", "preset", "status")},
            "window": {**asdict(analysis.window), "description": analysis.window.describe()},
            "include_simulated": analysis.include_simulated,
            "conditions": analysis.summary,
            "tests": [t.to_dict() for t in analysis.tests],
            "post_training": analysis.post_training,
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
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    return str(value)


def markdown(
    analysis: Analysis, data: dict[str, Any], figures: dict[str, list[Path]], folder: Path
) -> str:
    e = data["experiment"]
    lines = [
        f"# Analysis of {e['name']} (`{e['slug']}`)",
        "",
        f"Preset: `{e['preset']}`. Analysis window: {data['window']['description']}; full success means at least "
        f"{data['window']['threshold']} goals. Simulated participants {'included' if analysis.include_simulated else 'excluded'}.",
        "",
        "## Participants",
        "",
        "| condition | enrolled | excluded | analysed | none | partial | full |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in data["conditions"].items():
        excluded = ", ".join(f"{k}: {v}" for k, v in s["excluded"].items()) or "0"
        success = s.get("success", {})
        lines.append(
            f"| {name} | {s['enrolled']} | {excluded} | {s['analysed']} | {success.get('none', '—')} | "
            f"{success.get('partial', '—')} | {success.get('full', '—')} |"
        )
    lines += [
        "",
        "## Time to first goal",
        "",
        "Steps up to the first goal among agents that reached it; the others are censored at "
        "the window's end (and ranked last by MWU Time To Goal).",
        "",
        "| condition | reached | censored | mean | median |",
        "|---|---|---|---|---|",
    ]
    for name, s in data["conditions"].items():
        t = s.get("time_to_first_goal")
        if t:
            lines.append(
                f"| {name} | {t['reached']} | {t['censored']} | {fmt(t['mean'])} | "
                f"{fmt(t['median'])} |"
            )
    lines += [
        "",
        "## Tests",
        "",
        "| test | groups | n | statistic | p | better | method |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in data["tests"]:
        p = t["note"] if t["note"] else fmt(t["p_value"])
        lines.append(
            f"| {t['name']} | {' vs '.join(t['groups'])} | {', '.join(map(str, t['n']))} | {fmt(t['statistic'])} | "
            f"{p} | {t['better'] or '—'} | {t['method']} |"
        )
    lines += [
        "",
        "## Post-training tests",
        "",
        "| condition | qualified | off-path success (mean ± s.e.) | blocked path | positive circuits |",
        "|---|---|---|---|---|",
    ]
    for name, p in data["post_training"].items():
        lines.append(
            f"| {name} | {p['qualified']} | {fmt(p['off_path_success_mean'], 3)} ± {fmt(p['off_path_success_se'], 2)} | "
            f"{p['blocked_path_successes']} of {p['qualified']} | {p['positive_circuits']} ({fmt(p['positive_circuit_fraction'], 3)}) |"
        )
    lines += ["", "## Figures", ""]
    for name, paths in figures.items():
        lines.append(f"![{name}]({paths[0].relative_to(folder)})")
        lines.append("")
    lines += ["## Conventions", "", "```", (CONVENTIONS or "").strip(), "```", ""]
    return "\n".join(lines)


def html_page(text: str, figures: dict[str, list[Path]], folder: Path) -> str:
    """Self-contained HTML: the Markdown's tables rendered, figures embedded as data URIs."""
    body: list[str] = []
    in_table = False
    in_code = False
    for line in text.splitlines():
        if line.startswith("```"):
            body.append("</pre>" if in_code else "<pre>")
            in_code = not in_code
            continue
        if in_code:
            body.append(html.escape(line))
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= {"-"}:
                continue
            if not in_table:
                body.append(
                    "<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>"
                )
                in_table = True
            else:
                body.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("!["):
            name = line[2 : line.index("]")]
            png = figures[name][0]
            data = base64.b64encode(png.read_bytes()).decode()
            body.append(
                f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"></figure>'
            )
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    if in_table:
        body.append("</table>")
    style = (
        "body{font:15px/1.45 system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:1em 0;font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px}"
        "th{background:#f2f2f2}img{max-width:100%}pre{background:#f7f7f7;padding:1em;white-space:pre-wrap}"
    )
    return f'<!doctype html><html><head><meta charset="utf-8"><title>Kermitbot analysis</title><style>{style}</style></head><body>{"".join(body)}</body></html>'


def write_report(analysis: Analysis, folder: Path) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    data = results(analysis)
    figures = all_figures(analysis, folder / "figures")
    (folder / "results.json").write_text(json.dumps(data, indent=2, default=str), encoding="utf-8")
    write_participants(analysis, folder / "participants.csv")
    text = markdown(analysis, data, figures, folder)
    (folder / "report.md").write_text(text, encoding="utf-8")
    (folder / "report.html").write_text(html_page(text, figures, folder), encoding="utf-8")
    return {
        name: folder / name
        for name in ("report.html", "report.md", "results.json", "participants.csv")
    }
