"""Where the project's files are: the schema's migrations, the catalogues, the templates and
the static files sit beside the packages (the project is installed in place)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
