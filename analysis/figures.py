"""The report's figures (matplotlib, Agg): each saved as PNG and SVG."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from agent.planners.registry import algorithm_title
from analysis.analyze import Analysis
from analysis.effects import binomial_interval
from analysis.heatmaps import HeatMap
from analysis.metrics import SUCCESS_LEVELS

COLOURS = {"none": "#d9d9d9", "partial": "#8fbbe0", "full": "#2b6cb0"}


def save(figure: Figure, folder: Path, name: str) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{name}.png", folder / f"{name}.svg"]
    figure.savefig(paths[0], dpi=130, bbox_inches="tight")
    figure.savefig(paths[1], bbox_inches="tight")
    plt.close(figure)
    return paths


def condition_names(analysis: Analysis) -> list[str]:
    return [c["name"] for c in analysis.conditions]


def success_by_condition(analysis: Analysis, folder: Path) -> list[Path]:
    """Rates of full success and of reaching the water at least once, with exact
    (Clopper–Pearson) 95 % intervals and the counts above each bar."""
    names = condition_names(analysis)
    figure, ax = plt.subplots(figsize=(1.4 * len(names) + 3.5, 4.0))
    x = np.arange(len(names))
    for offset, (label, levels, colour) in zip(
        (-0.2, 0.2),
        (
            (f"full success (≥ {analysis.window.threshold} goals)", ("full",), COLOURS["full"]),
            ("reached the water at least once", ("partial", "full"), COLOURS["partial"]),
        ),
        strict=True,
    ):
        rates, low, high, texts = [], [], [], []
        for n in names:
            total = analysis.summary[n]["analysed"]
            hits = sum(analysis.summary[n]["success"][level] for level in levels)
            rate = hits / total if total else 0.0
            lo, hi = binomial_interval(hits, total) if total else (0.0, 0.0)
            rates.append(rate)
            low.append(rate - lo)
            high.append(hi - rate)
            texts.append(f"{hits}/{total}")
        ax.bar(
            x + offset, rates, 0.4, yerr=[low, high], capsize=3, color=colour, edgecolor="#444",
            label=label, error_kw={"ecolor": "#333", "lw": 1},
        )  # fmt: skip
        for xi, rate, up, text in zip(x + offset, rates, high, texts, strict=True):
            ax.text(xi, rate + up + 0.02, text, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 1.18)
    ax.set_yticks(np.linspace(0, 1, 6))
    ax.set_ylabel("share of analysed trainers")
    ax.set_title(f"Success by condition, in {analysis.window.describe()} (95 % exact intervals)")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "success_by_condition")


def ratio_by_condition(analysis: Analysis, folder: Path) -> list[Path]:
    names = condition_names(analysis)
    rng = np.random.default_rng(0)  # jitter only; fixed so reports are reproducible
    figure, ax = plt.subplots(figsize=(1.3 * len(names) + 4, 4.2))
    finite = [m.ratio for m in analysis.analysed() if math.isfinite(m.ratio)]
    top = max([*finite, 2.0]) * 1.3
    for i, name in enumerate(names):
        for level in SUCCESS_LEVELS:
            group = [
                m for m in analysis.analysed(name) if m.success == level and not math.isnan(m.ratio)
            ]
            ys = [m.ratio if math.isfinite(m.ratio) else top for m in group]
            xs = i + rng.uniform(-0.25, 0.25, len(ys))
            ax.scatter(
                xs,
                ys,
                color=COLOURS[level],
                edgecolor="#333",
                s=28,
                label=level if i == 0 else None,
                zorder=3,
                rasterized=len(ys) > 200,  # thousands of markers: an image inside the SVG
            )
    ax.axhline(1.0, color="#b33", linestyle="--", linewidth=1, label="as much positive as negative")
    ax.axhline(top, color="#999", linestyle=":", linewidth=1)
    ax.text(
        len(names) - 0.5,
        top,
        "no negative feedback",
        ha="right",
        va="bottom",
        fontsize=8,
        color="#666",
    )
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("cumulative positive / negative feedback")
    ax.set_title("Ratio of positive to negative feedback, by condition and success")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "ratio_by_condition")


def off_path_success(analysis: Analysis, folder: Path) -> list[Path] | None:
    names = [
        n for n in condition_names(analysis) if analysis.post_training.get(n, {}).get("qualified")
    ]
    if not names:
        return None
    means = [analysis.post_training[n]["off_path_success_mean"] for n in names]
    errors = [analysis.post_training[n]["off_path_success_se"] or 0.0 for n in names]
    blocked = [
        analysis.post_training[n]["blocked_path_successes"] / analysis.post_training[n]["qualified"]
        for n in names
    ]
    x = np.arange(len(names))
    figure, ax = plt.subplots(figsize=(1.4 * len(names) + 2, 3.8))
    ax.bar(
        x - 0.2,
        means,
        0.4,
        yerr=errors,
        capsize=4,
        color="#2b6cb0",
        label="off-path starts (mean ± s.e.)",
    )
    ax.bar(x + 0.2, blocked, 0.4, color="#e69f00", label="blocked path")
    ax.set_xticks(x, [f"{n}\n(n = {analysis.post_training[n]['qualified']})" for n in names])
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("fraction reaching the water in < 100 steps")
    ax.set_title("Post-training tests (agents with full success)")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "off_path_success")


P_COLOURS = ((0.01, "#8fd18a"), (0.05, "#c7e9b4"), (0.10, "#fff2ae"), (1.01, "#f4f4f4"))
"""Cell colours of the pairwise table by p (dark text stays readable on each)."""


def pvalue_table(analysis: Analysis, folder: Path) -> list[Path] | None:
    """000's Figure 13: every pair against every pairwise test, p and the better condition."""
    pairwise = [t for t in analysis.tests if len(t.groups) == 2]
    names = list(dict.fromkeys(t.name for t in pairwise))
    pairs = list(dict.fromkeys(tuple(t.groups) for t in pairwise))
    if not names:
        return None
    cells = {(tuple(t.groups), t.name): t for t in pairwise}
    figure, ax = plt.subplots(figsize=(1.9 * len(names) + 2.2, 0.62 * len(pairs) + 1.6))
    for i, pair in enumerate(pairs):
        for j, name in enumerate(names):
            t = cells.get((pair, name))
            if t is None or t.p_value is None:
                colour, text = "#ffffff", "not computed"
            else:
                colour = next(c for bound, c in P_COLOURS if t.p_value < bound)
                p = "p < 0.0001" if t.p_value < 0.0001 else f"p = {t.p_value:.4f}"
                text = f"{p}\n{t.better or 'neither'}"
            ax.add_patch(Rectangle((j, i), 1, 1, facecolor=colour, edgecolor="#999"))
            ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=8, color="#111")
    ax.set_xlim(0, len(names))
    ax.set_ylim(len(pairs), 0)
    ax.set_xticks(np.arange(len(names)) + 0.5, names, rotation=20, ha="right", fontsize=8)
    ax.set_yticks(np.arange(len(pairs)) + 0.5, [" vs ".join(p) for p in pairs], fontsize=8)
    ax.tick_params(length=0)
    ax.set_title("Every pair, every test (as 000 Figure 13): p and the better condition")
    handles = [Rectangle((0, 0), 1, 1, facecolor=c, edgecolor="#999") for _, c in P_COLOURS]
    ax.legend(
        handles, ["p < 0.01", "p < 0.05", "p < 0.10", "p ≥ 0.10"], frameon=False, fontsize=8,
        loc="upper left", bbox_to_anchor=(1.01, 1.0),
    )  # fmt: skip
    return save(figure, folder, "pvalues")


def learning_curves(analysis: Analysis, folder: Path) -> list[Path] | None:
    curves = [c for c in analysis.learning_curves if c.mean]
    if not curves:
        return None
    figure, ax = plt.subplots(figsize=(8.5, 4.2))
    for curve in curves:
        steps = np.arange(1, len(curve.mean) + 1)
        (line,) = ax.plot(steps, curve.mean, lw=1.6, label=f"{curve.condition} (n = {curve.n})")
        ax.fill_between(steps, curve.low, curve.high, color=line.get_color(), alpha=0.18, lw=0)
    ax.axhline(analysis.window.threshold, color="#888", ls=":", lw=1)
    ax.set_xlabel("step")
    ax.set_ylabel("goals reached (mean, 95 % CI)")
    ax.set_ylim(0, None)
    ax.set_title("Learning curves: goals reached by each step")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "learning_curves")


def behaviour_agreement(analysis: Analysis, folder: Path) -> list[Path] | None:
    curves = [c for c in analysis.behaviour if c.mean]
    if not curves:
        return None
    figure, ax = plt.subplots(figsize=(8.5, 4.2))
    for curve in curves:
        (line,) = ax.plot(
            curve.steps, curve.mean, lw=1.6, label=f"{curve.condition} (n = {curve.n})"
        )
        ax.fill_between(
            curve.steps, curve.low, curve.high, color=line.get_color(), alpha=0.18, lw=0
        )
    ax.set_xlabel("step")
    ax.set_ylabel("agreement with the target (mean, 95 % CI)")
    ax.set_ylim(0, 1.05)
    ax.set_title("Target behaviour: agreement of the greedy policy over training")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "behaviour_agreement")


def survival_curves(analysis: Analysis, folder: Path) -> list[Path] | None:
    curves = analysis.survival
    if not curves:
        return None
    figure, ax = plt.subplots(figsize=(8.5, 4.2))
    for curve in curves:
        (line,) = ax.step(
            curve.times, curve.survival, where="post", lw=1.6,
            label=f"{curve.condition} (n = {curve.n}, censored {len(curve.censored_at)})",
        )  # fmt: skip
        ax.fill_between(
            curve.times, curve.low, curve.high, step="post", color=line.get_color(), alpha=0.15,
            lw=0,
        )  # fmt: skip
        if curve.censored_at:
            at = np.array(curve.censored_at)
            level = [curve.survival[int(np.searchsorted(curve.times, t, "right")) - 1] for t in at]
            ax.plot(at, level, "|", color=line.get_color(), ms=9, mew=1.5)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("step")
    ax.set_ylabel("share not yet at the water")
    ax.set_title("Time to first goal (Kaplan–Meier, 95 % CI; | censored)")
    ax.legend(frameon=False, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(figure, folder, "time_to_first_goal")


def draw_walls(ax: Axes, heat: HeatMap) -> None:
    grid = heat.grid
    for wall in grid.walls:
        a, b = sorted(wall)
        if a[1] == b[1]:  # side by side: a vertical wall between them
            ax.plot([b[0] - 0.5, b[0] - 0.5], [a[1] - 0.5, a[1] + 0.5], color="#111", lw=2.2)
        else:
            ax.plot([a[0] - 0.5, a[0] + 0.5], [b[1] - 0.5, b[1] - 0.5], color="#111", lw=2.2)
    ax.add_patch(
        Rectangle((-0.5, -0.5), grid.width, grid.height, fill=False, edgecolor="#111", lw=2.2)
    )
    for cell, mark in ((grid.start, "S"), (grid.goal, "G"), (heat.pit, "F")):
        if cell is not None:
            ax.text(
                cell[0], cell[1], mark, ha="center", va="center", fontsize=7, color="#111",
                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none"},
            )  # fmt: skip


def heat_maps(analysis: Analysis, folder: Path) -> list[Path] | None:
    maps = analysis.heat_maps
    if not maps:
        return None
    figure, axes = plt.subplots(2, len(maps), figsize=(2.9 * len(maps) + 1.2, 6.4), squeeze=False)
    figure.subplots_adjust(left=0.08, right=0.86, top=0.86, bottom=0.03, wspace=0.08, hspace=0.12)
    top = max(max(max(h.vi.values()), max(h.avi.values())) for h in maps)
    top = max(top, 1e-9)
    cmap = matplotlib.colormaps["Reds"].with_extremes(bad="#5a5a5a")
    image = None
    for col, heat in enumerate(maps):
        for row, (label, values) in enumerate(
            ((algorithm_title("vi"), heat.vi), (algorithm_title("avi"), heat.avi))
        ):
            grid = np.full((heat.grid.height, heat.grid.width), np.nan)
            for (x, y), v in values.items():
                grid[y, x] = max(v, 0.0)
            ax = axes[row][col]
            image = ax.imshow(grid, cmap=cmap, vmin=0, vmax=top)
            draw_walls(ax, heat)
            ax.add_patch(
                Rectangle(
                    (heat.agent_cell[0] - 0.3, heat.agent_cell[1] - 0.3), 0.6, 0.6,
                    fill=False, lw=2, edgecolor="#1f6feb",
                )
            )  # fmt: skip
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(
                    f"run {heat.run_id}: first goal at step {heat.time_to_first_goal},\n"
                    f"stopped at step {heat.stop_step}",
                    fontsize=8,
                )
            if col == 0:
                ax.set_ylabel(label)
    if image is not None:
        bar = figure.add_axes((0.89, 0.12, 0.025, 0.66))
        figure.colorbar(image, cax=bar, label="state value V(s) (negative shown as 0)")
    figure.suptitle(
        "Value functions from the same experience (cf. main paper, Figure 11); "
        "blue square: the agent; grey: blocked cells",
        fontsize=10,
    )
    return save(figure, folder, "heat_maps")


def all_figures(analysis: Analysis, folder: Path) -> dict[str, list[Path]]:
    made: dict[str, list[Path]] = {}
    for name, draw in (
        ("success_by_condition", success_by_condition),
        ("ratio_by_condition", ratio_by_condition),
        ("off_path_success", off_path_success),
        ("pvalues", pvalue_table),
        ("learning_curves", learning_curves),
        ("behaviour_agreement", behaviour_agreement),
        ("time_to_first_goal", survival_curves),
        ("heat_maps", heat_maps),
    ):
        paths = draw(analysis, folder)
        if paths:
            made[name] = paths
    return made
