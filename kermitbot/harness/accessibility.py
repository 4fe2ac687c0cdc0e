"""axe-core (the npm package package-lock.json locks) run in a page of any engine: the serious
and critical violations of the WCAG rules it checks."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

from kermitbot.harness.engines import EnginePage

AXE = Path(__file__).resolve().parents[2] / "node_modules" / "axe-core" / "axe.min.js"
SERIOUS = ("serious", "critical")

_RUN = """async (impacts) => {
  const result = await axe.run(document, { resultTypes: ["violations"] });
  return result.violations.filter((v) => impacts.includes(v.impact)).map((v) => ({
    id: v.id, impact: v.impact, help: v.help,
    nodes: v.nodes.map((n) => `${n.target.join(" ")}: ${n.failureSummary}`),
  }));
}"""


@cache
def _axe_source() -> str:
    return AXE.read_text(encoding="utf-8")


def serious_violations(page: EnginePage) -> list[dict[str, Any]]:
    """The page's violations of impact serious or critical, as it is now."""
    # axe's own text as the body of the function evaluated: the pages' Content Security
    # Policy forbids eval, which a driver's own evaluation is exempt from
    if not page.evaluate("() => Boolean(window.axe)"):
        page.evaluate(f"() => {{\n{_axe_source()}\n}}")
    return list(page.evaluate(_RUN, list(SERIOUS)))
