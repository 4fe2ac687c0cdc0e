"""The kermitbot command: run the study server, set a study up, simulate trainers, drive a
running server. (The analysis command reads a study's data.)"""

from __future__ import annotations

from collections.abc import Sequence

from kermitbot.cli import clients, server, simulation, study
from kermitbot.cli.common import run


def main(argv: Sequence[str] | None = None) -> int:
    modules = (server.register, study.register, simulation.register, clients.register)
    return run("kermitbot", __doc__ or "", modules, argv)
