"""The report's figures (matplotlib, Agg): each saved as PNG and SVG."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from agent.planners.registry import algorithm_title
from analysis.analyze import Analysis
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
    names = condition_names(analysis)
    figure, ax = plt.subplots(figsize=(1.3 * len(names) + 2, 3.8))
    bottom = np.zeros(len(names))
    for level in SUCCESS_LEVELS:
        counts = np.array([analysis.summary[n]["success"][level] for n in names], dtype=float)
        ax.bar(names, counts, bottom=bottom, color=COLOURS[level], edgecolor="#555", label=level)
        bottom += counts
    ax.set_ylabel("trainers (after exclusions)")
    ax.set_title(
        f"Success by condition (full: ≥ {analysis.window.threshold} goals "
        f"in {analysis.window.describe()})"
    )
    ax.legend(title="success", frameon=False)
    return save(figure, folder, "success_by_condition")


def ratio_by_condition(analysis: Analysis, folder: Path) -> list[Path]:
    names = condition_names(analysis)
    rng = np.random.default_rng(0)  # jitter only; fixed so reports are reproducible
    figure, ax = plt.subplots(figsize=(1.3 * len(names) + 2, 4.2))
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
    ax.legend(frameon=False, fontsize=8, loc="lower right")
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
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction reaching the water in < 100 steps")
    ax.set_title("Post-training tests (agents with full success)")
    ax.legend(frameon=False, fontsize=8)
    return save(figure, folder, "off_path_success")


def pvalue_table(analysis: Analysis, folder: Path) -> list[Path] | None:
    names = condition_names(analysis)
    if len(names) < 2:
        return None
    tests = [t for t in analysis.tests if t.name.startswith("Fisher Success")]
    grid = np.full((len(names), len(names)), np.nan)
    for t in tests:
        if t.p_value is not None:
            i, j = names.index(t.groups[0]), names.index(t.groups[1])
            grid[i, j] = grid[j, i] = t.p_value
    figure, ax = plt.subplots(figsize=(1.1 * len(names) + 2, 1.0 * len(names) + 1))
    ax.imshow(np.where(np.isnan(grid), 1.0, grid), cmap="Blues_r", vmin=0, vmax=0.2)
    for i in range(len(names)):
        for j in range(len(names)):
            text = "—" if i == j else ("n/a" if np.isnan(grid[i, j]) else f"{grid[i, j]:.4f}")
            ax.text(j, i, text, ha="center", va="center", fontsize=9, color="#000")
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.set_title(tests[0].name + " p-values" if tests else "p-values")
    return save(figure, folder, "pvalues")


def heat_maps(analysis: Analysis, folder: Path) -> list[Path] | None:
    maps = analysis.heat_maps
    if not maps:
        return None
    figure, axes = plt.subplots(2, len(maps), figsize=(2.6 * len(maps), 5.4), squeeze=False)
    for col, heat in enumerate(maps):
        top = max(max(heat.vi.values()), max(heat.avi.values()), 1e-9)
        for row, (label, values) in enumerate(
            ((algorithm_title("vi"), heat.vi), (algorithm_title("avi"), heat.avi))
        ):
            grid = np.full((6, 6), np.nan)
            for (x, y), v in values.items():
                grid[y, x] = max(v, 0.0)
            ax = axes[row][col]
            ax.imshow(grid, cmap="Reds", vmin=0, vmax=top)
            ax.add_patch(
                Rectangle(
                    (heat.agent_cell[0] - 0.3, heat.agent_cell[1] - 0.3), 0.6, 0.6, fill=False, lw=2
                )
            )
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(
                    f"run {heat.run_id}\nfirst goal at step {heat.time_to_first_goal}"
                    f"\nstopped at step {heat.stop_step}",
                    fontsize=8,
                )
            if col == 0:
                ax.set_ylabel(label)
    figure.suptitle("Value functions from the same experience (cf. main paper, Figure 11)")
    return save(figure, folder, "heat_maps")


def all_figures(analysis: Analysis, folder: Path) -> dict[str, list[Path]]:
    made: dict[str, list[Path]] = {}
    for name, draw in (
        ("success_by_condition", success_by_condition),
        ("ratio_by_condition", ratio_by_condition),
        ("off_path_success", off_path_success),
        ("pvalues", pvalue_table),
        ("heat_maps", heat_maps),
    ):
        paths = draw(analysis, folder)
        if paths:
            made[name] = paths
    return made
