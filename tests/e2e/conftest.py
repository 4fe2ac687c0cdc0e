"""The browser tests' fixture: a real server process with one short study."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.study_server import StudyServer, study_server


@pytest.fixture
def server(tmp_path: Path) -> Iterator[StudyServer]:
    with study_server(tmp_path) as running:
        yield running
