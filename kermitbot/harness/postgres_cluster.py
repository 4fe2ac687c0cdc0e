"""A PostgreSQL cluster of a test's own (``initdb`` in a temporary folder, its own port), to
stop, crash and restart while a study runs: never the machine's service.

PostgreSQL refuses to run as root; as root the cluster runs as the ``postgres`` user.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

StopMode = Literal["smart", "fast", "immediate"]
"""``pg_ctl stop -m``: fast ends every session and checkpoints; immediate is a crash (the
next start recovers from the write-ahead log)."""


class ClusterError(RuntimeError):
    """initdb or pg_ctl failed (their output, and the server's log, are the message)."""


def binaries() -> Path:
    """The folder of ``initdb`` and ``pg_ctl`` (Debian keeps them off the PATH)."""
    found = shutil.which("pg_config")
    if found is not None:
        folder = subprocess.run([found, "--bindir"], capture_output=True, text=True, check=True)
        return Path(folder.stdout.strip())
    initdb = shutil.which("initdb")
    if initdb is None:
        raise ClusterError("PostgreSQL's server binaries (initdb, pg_ctl) are not installed")
    return Path(initdb).parent


@dataclass
class PostgresCluster:
    folder: Path
    port: int
    host: str = "127.0.0.1"
    launcher: tuple[str, ...] = ()
    """What runs its commands on another host (``harness.hosts``)."""

    @property
    def data(self) -> Path:
        return self.folder / "data"

    @property
    def log(self) -> Path:
        return self.folder / "server.log"

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://postgres@{self.host}:{self.port}/postgres"

    def _run(self, program: str, *arguments: str) -> str:
        command = [str(binaries() / program), *arguments]
        if os.geteuid() == 0:
            command = ["runuser", "-u", "postgres", "--", *command]
        command = [*self.launcher, *command]
        done = subprocess.run(command, capture_output=True, text=True, cwd=self.folder)
        if done.returncode != 0:
            server_log = self.log.read_text(errors="replace") if self.log.exists() else ""
            raise ClusterError(f"{program} failed:\n{done.stdout}{done.stderr}\n{server_log}")
        return done.stdout

    def init(self) -> None:
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "--no-sync")
        # initdb trusts local connections only; a test's other hosts share its network
        with (self.data / "pg_hba.conf").open("a") as rules:
            rules.write("host all all samenet trust\n")

    def start(self) -> None:
        options = f"-p {self.port} -c listen_addresses={self.host} -k {self.folder}"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", options, "-w", "start")

    def stop(self, mode: StopMode = "fast") -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop")

    def outage(self, mode: StopMode, seconds: float) -> None:
        """Stop the server (``mode``), keep it down ``seconds``, start it again."""
        self.stop(mode)
        time.sleep(seconds)
        self.start()


@contextmanager
def temporary_cluster(
    port: int, host: str = "127.0.0.1", launcher: Sequence[str] = ()
) -> Iterator[PostgresCluster]:
    """A new cluster listening on ``host:port``, removed afterwards (stopped if still up)."""
    folder = Path(tempfile.mkdtemp(prefix="kermitbot-pg-"))
    cluster = PostgresCluster(folder, port, host, tuple(launcher))
    try:
        if os.geteuid() == 0:
            shutil.chown(folder, "postgres", "postgres")
        cluster.init()
        cluster.start()
        yield cluster
    finally:
        if (cluster.data / "postmaster.pid").exists():
            with suppress(ClusterError):
                cluster.stop("immediate")
        shutil.rmtree(folder, ignore_errors=True)
