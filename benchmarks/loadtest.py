"""Step timing and commit latency under load: starts a server on a fresh SQLite (or the
given) database and runs ``kermitbot loadtest`` against it for each participant count.

Run: ``python benchmarks/loadtest.py [--participants 50 200] [--duration 30] [--db URL]``.
The load generator shares this machine's two cores with the server, so its own scheduling
jitter is part of the figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # for tests.live_server

from app.main import prepare_database
from app.settings import Settings
from tests.live_server import free_port, start_server, stop_server, wait_for_port


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, nargs="+", default=[50, 200])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--db", help="database URL (default: a fresh SQLite file per run)")
    args = parser.parse_args()
    for n in args.participants:
        with tempfile.TemporaryDirectory() as folder:
            url = args.db or f"sqlite:///{Path(folder) / 'load.db'}"
            prepare_database(Settings(database_url=url)).dispose()
            port = free_port()
            server = start_server(url, port)
            wait_for_port(server, port)
            try:
                command = [
                    sys.executable,
                    "-m",
                    "app",
                    "loadtest",
                    "--url",
                    f"http://127.0.0.1:{port}",
                ]
                command += ["--participants", str(n), "--duration", str(args.duration)]
                command += ["--server-pid", str(server.pid), "--json"]
                result = subprocess.run(command, capture_output=True, text=True, check=False)
            finally:
                stop_server(server)
        lines = result.stdout.strip().splitlines()
        print("\n".join(lines[:-1]))
        report = json.loads(lines[-1])
        meets = report["step_interval_error_ms"]["p99"] <= 20 and report["presses_lost"] == 0
        print(f"  → meets p99 ≤ 20 ms and zero loss: {meets}\n")


if __name__ == "__main__":
    main()
