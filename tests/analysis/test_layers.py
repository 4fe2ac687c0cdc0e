"""Analysis depends on the schema, not on the server: it imports without the web stack."""

from __future__ import annotations

import subprocess
import sys

CHECK = """
import sys
import analysis.cli, analysis.analyze, analysis.data, analysis.figures, analysis.report
server = [m for m in sys.modules if m.split(".")[0] in ("fastapi", "starlette", "uvicorn")
          or (m.startswith("app") and not (m == "app" or m.startswith("app.db")))]
print(" ".join(sorted(server)))
"""


def test_analysis_imports_only_the_schema_of_the_server() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK], capture_output=True, text=True, check=True
    ).stdout
    assert out.split() == []
