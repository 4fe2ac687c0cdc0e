"""A real server process on a free port, for tests that need real sockets."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any


class ServerDidNotStartError(RuntimeError):
    """The server process did not listen on its port in time (its output is the message)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def start_server(database_url: str, port: int, **env: str) -> subprocess.Popen[bytes]:
    """``kermitbot serve`` in a new process, settings given as KERMITBOT_* variables."""
    return launch_server(database_url, port, env)


def launch_server(
    database_url: str,
    port: int,
    env: Mapping[str, str],
    host: str = "127.0.0.1",
    launcher: Sequence[str] = (),
    environment: Mapping[str, str] | None = None,
) -> subprocess.Popen[bytes]:
    """``kermitbot serve`` on ``host:port``, settings ``env`` given as KERMITBOT_* variables;
    ``launcher``: what runs it on another host (``harness.hosts``); ``environment``: other
    variables (uvicorn's ``FORWARDED_ALLOW_IPS``)."""
    # every test client and load generator comes from the loopback address: one address
    defaults = {"newcomers_per_address": "1000000"}
    settings = {**defaults, **env}
    variables = {
        **os.environ,
        **(environment or {}),
        **{f"KERMITBOT_{k.upper()}": v for k, v in settings.items()},
    }
    command = [
        *launcher,
        sys.executable,
        "-m",
        "kermitbot",
        "serve",
        "--host",
        host,
        "--port",
        str(port),
        "--db",
        database_url,
    ]
    # a file, not a pipe: a chatty server never blocks on it; closed by stop_server
    log = tempfile.TemporaryFile()  # noqa: SIM115
    process = subprocess.Popen(
        [*command, "--log-level", "warning"], env=variables, stdout=log, stderr=subprocess.STDOUT
    )
    LOGS[process.pid] = log
    return process


LOGS: dict[int, Any] = {}


def output_of(process: subprocess.Popen[bytes]) -> str:
    log = LOGS.get(process.pid)
    if log is None:
        return ""
    log.seek(0)
    return str(log.read().decode(errors="replace"))


def wait_for_port(
    process: subprocess.Popen[bytes], port: int, timeout: float = 30.0, host: str = "127.0.0.1"
) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.05)
    process.kill()
    raise ServerDidNotStartError(f"server did not start:\n{output_of(process)}")


def stop_server(process: subprocess.Popen[bytes]) -> str:
    """Stop the server (SIGTERM, then SIGKILL after 10 s); returns everything it printed."""
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    printed = output_of(process)
    log = LOGS.pop(process.pid, None)
    if log is not None:
        log.close()
    return printed


@contextmanager
def live_server(database_url: str, **env: str) -> Iterator[str]:
    """Run ``kermitbot serve`` on ``database_url``; yields its base URL."""
    port = free_port()
    process = start_server(database_url, port, **env)
    wait_for_port(process, port)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_server(process)
