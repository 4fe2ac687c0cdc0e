"""The names of the papers' tests, as the analysis labels its results and as the papers'
results (``analysis.papers``) are matched to them."""

from __future__ import annotations

from agent.presets import get_preset

MWU_EPISODES_FINISHED = "MWU Episodes Finished"
MWU_TIME_TO_GOAL = "MWU Time To Goal"


def fisher_success(threshold: int) -> str:
    """The Fisher test of success: reaching the water ``threshold`` times in the window."""
    return f"Fisher Success ({threshold})"


def preset_fisher_success(preset: str) -> str:
    """``fisher_success`` at the threshold of the preset's analysis window."""
    return fisher_success(get_preset(preset).analysis.threshold)
