"""Debian's nginx, run by a test with a configuration the docs publish, unchanged: the test
writes only nginx's main file around it (where its pid, logs and temporary files go) and the
TLS certificate it names."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from kermitbot.study.files import ROOT

DOCUMENTED = ROOT / "docs" / "nginx" / "kermitbot.conf"
"""The configuration ``docs/deployment.md`` tells operators to use."""
CERTIFICATE, KEY = "tls/kermitbot.crt", "tls/kermitbot.key"
"""Where that configuration looks for them, beside nginx's main file (Debian: /etc/nginx)."""


class NginxError(RuntimeError):
    """nginx refused its configuration or did not start (its error log is the message)."""


@dataclass
class Nginx:
    folder: Path
    process: subprocess.Popen[bytes]

    @property
    def error_log(self) -> str:
        path = self.folder / "error.log"
        return path.read_text(errors="replace") if path.exists() else ""

    @property
    def access_log(self) -> str:
        path = self.folder / "access.log"
        return path.read_text(errors="replace") if path.exists() else ""


def main_file(folder: Path, site: Path) -> str:
    temporary = "\n".join(
        f"    {kind}_temp_path {folder / kind};"
        for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    return f"""user root;
worker_processes 1;
daemon off;
pid {folder / "nginx.pid"};
error_log {folder / "error.log"} info;
events {{ worker_connections 1024; }}
http {{
    access_log {folder / "access.log"};
{temporary}
    include {site};
}}
"""


@contextmanager
def nginx(
    certificate_pem: bytes,
    key_pem: bytes,
    launcher: Sequence[str] = (),
    site: Path = DOCUMENTED,
    ready: tuple[str, int] | None = None,
) -> Iterator[Nginx]:
    """nginx in the foreground with ``site`` included in its http block, until the block
    ends; ``ready``: an address and port to wait for (reachable from this host)."""
    binary = shutil.which("nginx") or "/usr/sbin/nginx"
    folder = Path(tempfile.mkdtemp(prefix="kermitbot-nginx-"))
    (folder / "tls").mkdir()
    (folder / CERTIFICATE).write_bytes(certificate_pem)
    (folder / KEY).write_bytes(key_pem)
    (folder / KEY).chmod(0o600)
    conf = folder / "nginx.conf"
    conf.write_text(main_file(folder, site))
    command = [*launcher, binary, "-p", str(folder), "-c", str(conf)]
    checked = subprocess.run([*command, "-t"], capture_output=True, text=True)
    if checked.returncode != 0:
        raise NginxError(f"nginx refused its configuration:\n{checked.stderr}")
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    server = Nginx(folder, process)
    try:
        if ready is not None:
            wait_until_listening(*ready, process=process, server=server)
        yield server
    finally:
        process.send_signal(signal.SIGQUIT)  # graceful: finish the requests in flight
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        shutil.rmtree(folder, ignore_errors=True)


def wait_until_listening(
    address: str, port: int, process: subprocess.Popen[bytes], server: Nginx, timeout: float = 15.0
) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        try:
            with socket.create_connection((address, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise NginxError(f"nginx did not listen on {address}:{port}:\n{server.error_log}")
