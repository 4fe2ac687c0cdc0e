"""Step timing, commit latency and loss under load, for a sweep of participant counts.

For each count: a fresh database (SQLite file, or a new PostgreSQL database with ``--postgres``),
``--servers`` server processes on it, and ``kermitbot loadtest`` against them (participants
arrive at ``--arrivals`` a second, 10 by default; 30 s are measured from ``--settle`` seconds
after the last arrived, 60 by default). Participants train in the VI-TAMER conditions
of the continuing-task preset, with ``--algorithm avi`` in aVI-TAMER conditions (1,000 planning
trajectories a step, the default), or with ``--algorithm failure-state`` in that preset's four
conditions (half of them aVI-TAMER). Practice is cut to 5 steps so that everyone measured is
in training. Prints one line per count and the largest count that meets the target: every
participant in training throughout the measurement (N concurrent participants), p99
step-interval error ≤ 20 ms (as received) and nothing lost: every press the load generator sent
is in the database once the servers have stopped ("unacked" counts those it saw no
acknowledgement of within 10 s of its end, stored or not). With a short ``--settle`` (say 10)
the measurement overlaps the last arrivals' phase changes instead: a figure of a burst of
arrivals, not of N concurrent participants (who are then fewer than N).

Run: ``python benchmarks/loadtest.py [--participants 200 400 600] [--postgres] [--algorithm avi]``.
With ``--profile DIR``, py-spy (``pip install py-spy``; root, or ptrace allowed) samples the
server process through the measured seconds and leaves its collapsed stacks in
``DIR/server-N.txt``, summarised by ``benchmarks/profile_summary.py``.
The load generator shares this machine's cores with the servers (and PostgreSQL), so its own
scheduling delay is in the "as received" figures; "as sent" leaves it out. "stolen %" is the
share of the machine's CPU time the hypervisor gave to other guests during the measurement
(``steal`` in /proc/stat): on a shared virtual machine it varies from run to run and is the
largest source of the figures' spread.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import func, select

# for kermitbot.harness.live_server and tests.conftest
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agent.presets import get_preset
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.databases import fresh_postgres_url
from kermitbot.harness.live_server import free_port, start_server, stop_server, wait_for_port
from kermitbot.study.database import Database
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Press

TARGET_P99_MS = 20.0
CONDITIONS = {
    "vi": "VI-TAMER conditions",
    "avi": "aVI-TAMER conditions (1,000 trajectories a step)",
    "failure-state": "the failure-state preset (half VI-TAMER, half aVI-TAMER)",
}


@contextmanager
def fresh_database(postgres: bool) -> Iterator[str]:
    if postgres:
        yield from fresh_postgres_url()  # a new database on 127.0.0.1:5432, dropped after
        return
    with tempfile.TemporaryDirectory() as folder:
        yield f"sqlite:///{Path(folder) / 'load.db'}"


def prepare(url: str, algorithm: str) -> str:
    """The schema, and the experiment to load; returns its slug."""
    db = prepare_database(Settings(database_url=url))
    if algorithm == "vi":
        db.dispose()
        return "demo"  # the continuing-task preset: VI-TAMER at five discount factors
    if algorithm == "failure-state":
        conditions = list(get_preset("failure-state").conditions)  # half VI, half aVI
    else:
        preset = get_preset("local-bias")
        conditions = [c for c in preset.conditions if c.run.learner.algorithm == "avi"]
    with db.transaction() as session:
        create_experiment(session, "load", conditions, name=f"Load: {algorithm}")
    db.dispose()
    return "load"


def profile_later(pid: int, n: int, args: argparse.Namespace) -> threading.Thread | None:
    """py-spy on the first server through the measured seconds (from the last arrival plus
    the settling time), or None without ``--profile``."""
    if args.profile is None:
        return None
    spy = shutil.which("py-spy")
    if spy is None:
        raise SystemExit("--profile needs py-spy on the PATH: pip install py-spy")
    folder = Path(args.profile)
    folder.mkdir(parents=True, exist_ok=True)
    command = [spy, "record", "--pid", str(pid), "--duration", str(int(args.duration))]
    command += ["--rate", "200", "--format", "raw", "--nonblocking"]
    command += ["--output", str(folder / f"server-{n}.txt")]
    delay = n / args.arrivals + args.settle

    def run() -> None:
        threading.Event().wait(delay)
        subprocess.run(command, capture_output=True, check=False)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def one_run(n: int, args: argparse.Namespace) -> dict[str, Any]:
    with fresh_database(args.postgres) as url:
        slug = prepare(url, args.algorithm)
        ports = [free_port() for _ in range(args.servers)]
        servers = [start_server(url, port, practice_steps="5") for port in ports]
        try:
            for server, port in zip(servers, ports, strict=True):
                wait_for_port(server, port, timeout=60)
            command = [sys.executable, "-m", "kermitbot", "loadtest", "--experiment", slug]
            command += ["--url", *(f"http://127.0.0.1:{port}" for port in ports)]
            command += ["--participants", str(n), "--duration", str(args.duration)]
            command += ["--server-pid", *(str(s.pid) for s in servers), "--json"]
            command += ["--ramp", str(n / args.arrivals), "--settle", str(args.settle)]
            sampler = profile_later(servers[0].pid, n, args)
            result = subprocess.run(command, capture_output=True, text=True, check=False)
            if sampler is not None:
                sampler.join()
        finally:
            for server in servers:
                stop_server(server)
        stored = presses_stored(url)
    lines = result.stdout.strip().splitlines()
    if not lines or not lines[-1].startswith("{"):
        raise SystemExit(f"loadtest failed:\n{result.stdout}\n{result.stderr}")
    report: dict[str, Any] = json.loads(lines[-1])
    report["presses_stored"] = stored
    return report


def presses_stored(url: str) -> int:
    """Key presses in the database once the servers have stopped: the load generator can only
    tell presses acknowledged in time, not presses stored."""
    db = Database(url)
    try:
        with db.session() as session:
            return int(session.scalar(select(func.count()).select_from(Press)) or 0)
    finally:
        db.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, nargs="+", default=[200, 400, 600])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--servers", type=int, default=1, help="server processes, one database")
    parser.add_argument("--postgres", action="store_true", help="PostgreSQL at 127.0.0.1:5432")
    parser.add_argument(
        "--algorithm",
        choices=["vi", "avi", "failure-state"],
        default="vi",
        help="VI-TAMER conditions, aVI-TAMER conditions, or the failure-state preset's mix",
    )
    parser.add_argument(
        "--arrivals", type=float, default=10.0, help="participants arriving per second"
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=60.0,
        help="seconds after the last arrival before measuring (time to reach training)",
    )
    parser.add_argument("--profile", metavar="DIR", help="sample the server with py-spy")
    args = parser.parse_args()
    database = "PostgreSQL" if args.postgres else "SQLite"
    print(
        f"{database}, {args.servers} server process(es), "
        f"{CONDITIONS[args.algorithm]}, {args.arrivals:g} arrivals a second, "
        f"{args.duration:g} s measured after"
    )
    print(
        "participants | interval error p50 / p99 / max ms (received) | p99 (sent) | "
        "ack p50 / p99 ms | unacked | lost | dup | server CPU % | µs/step | generator CPU % | "
        "stolen % | in training | meets"
    )
    largest = None
    for n in args.participants:
        r = one_run(n, args)
        e, s = r["step_interval_error_ms"], r["sent_interval_error_ms"]
        a = r["press_to_commit_ms"]
        lost = r["presses_sent"] - r["presses_stored"]
        unacknowledged, failed = r["presses_lost"], r["failed_participants"]
        concurrent = r["training_when_measured"] == n
        meets = e["p99"] <= TARGET_P99_MS and lost == 0 and not failed and concurrent
        if meets:
            largest = n
        print(
            f"{n:>12} | {e['p50']:6.1f} / {e['p99']:6.1f} / {e['max']:6.1f} | {s['p99']:6.1f} | "
            f"{a['p50']:6.1f} / {a['p99']:6.1f} | {unacknowledged} | {lost} | "
            f"{r['presses_duplicated']} | "
            f"{r.get('server_cpu_percent', 0):4.0f} | {r.get('server_cpu_us_per_step', 0):5.0f} | "
            f"{r['load_generator_cpu_percent']:4.0f} | {r['stolen_cpu_percent']:3.0f} | "
            f"{r['training_when_measured']:>5} | {'yes' if meets else 'no'}",
            flush=True,
        )
    print(
        f"largest count meeting p99 ≤ {TARGET_P99_MS:g} ms with nothing lost, all in training: "
        f"{largest}"
    )


if __name__ == "__main__":
    main()
