"""The layers of ``docs/architecture.md``: every import in every package points down (or
within its layer), nothing imports the tests, and the analysis loads without the web stack."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

LAYERS: tuple[tuple[str, ...], ...] = (
    ("agent",),
    ("kermitbot.environments",),
    ("kermitbot.study",),
    ("kermitbot.simulation",),
    ("analysis",),
    ("app",),
    ("kermitbot.clients",),
    ("kermitbot.harness",),
    ("kermitbot.cli", "kermitbot.__main__"),
    ("benchmarks", "migrations", "tests"),
)
"""Lowest first, as ``docs/architecture.md`` draws them."""

PACKAGES = ("agent", "kermitbot", "analysis", "app", "benchmarks", "migrations", "tests")
INSTALLED = {"agent*", "app*", "analysis*", "kermitbot*"}


def layer_of(module: str) -> int | None:
    """The index in ``LAYERS`` of the longest prefix naming ``module``; None outside."""
    best: tuple[int, int] | None = None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            named = module == prefix or module.startswith(prefix + ".")
            if named and (best is None or len(prefix) > best[1]):
                best = (index, len(prefix))
    return None if best is None else best[0]


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in the file, in functions too."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]
    return found


def project_files() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


def test_the_layer_map_places_every_project_module() -> None:
    files = project_files()
    assert len(files) > 150  # the walk found the project, not an empty folder
    assert [module_name(p) for p in files if layer_of(module_name(p)) is None] == ["kermitbot"]


def test_every_import_points_down_or_within_its_layer() -> None:
    upward = []
    checked = 0
    for path in project_files():
        source = layer_of(module_name(path))
        for line, imported in imports_of(path):
            target = layer_of(imported)
            if target is None or imported == "kermitbot":
                continue
            checked += 1
            assert source is not None
            if target > source:
                upward.append(f"{path.relative_to(ROOT)}:{line} imports {imported}")
    assert checked > 500
    assert upward == []


def test_nothing_but_the_tests_imports_the_tests() -> None:
    offenders = [
        f"{path.relative_to(ROOT)}:{line}"
        for path in project_files()
        if not module_name(path).startswith("tests")
        for line, imported in imports_of(path)
        if imported == "tests" or imported.startswith("tests.")
    ]
    assert offenders == []


def test_the_umbrella_package_imports_nothing() -> None:
    """Importing ``kermitbot.study`` must not load the command lines above it."""
    assert imports_of(ROOT / "kermitbot" / "__init__.py") == []


def test_the_installed_packages_are_the_layers_packages() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert set(project["tool"]["setuptools"]["packages"]["find"]["include"]) == INSTALLED


@pytest.mark.parametrize(
    ("fixture", "expected"),
    [
        ("app.live.protocol", 5),
        ("kermitbot.study.models", 2),
        ("kermitbot.cli.main", 8),
        ("kermitbot", None),
        ("tests.app.factories", 9),
    ],
)
def test_layer_of_takes_the_longest_prefix(fixture: str, expected: int | None) -> None:
    assert layer_of(fixture) == expected


CHECK = """
import sys
import analysis.analyze, analysis.data, analysis.figures, analysis.report, analysis.power
import kermitbot.simulation.study
server = [m for m in sys.modules if m.split(".")[0] in ("app", "fastapi", "starlette", "uvicorn")]
print(" ".join(sorted(server)))
"""


def test_the_analysis_and_the_simulation_load_without_the_server() -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout
    assert out.split() == []
