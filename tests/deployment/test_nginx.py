"""The documented deployment, for real: nginx with exactly ``docs/nginx/kermitbot.conf`` and
a certificate made for the test, two ``kermitbot serve`` processes and PostgreSQL, each on a
host of its own (network namespaces on a bridge), and a participant in Chromium over
``https``/``wss`` from the study link to the completion code, whose server is killed mid-way.

    this machine 10.0.0.1 (Chromium, the tests' clients)
      └─ bridge ── proxy 10.0.0.10 (nginx :80, :443)
                ├─ app1 10.0.0.11 (kermitbot serve :8000)
                ├─ app2 10.0.0.12 (kermitbot serve :8000)
                └─ db   10.0.0.20 (PostgreSQL :5432)
"""

from __future__ import annotations

import base64
import hashlib
import json
import ssl
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import pytest
import trustme
from cryptography import x509
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import select

from agent.config import LearnerConfig
from agent.engine import RunSpec, StopRule
from agent.gridworld import TaskSpec
from agent.presets import ConditionSpec
from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.browser import (
    CHROMIUM,
    CHROMIUM_ARGS,
    consent_and_read_the_instructions,
    drive_to_the_water_twice,
)
from kermitbot.harness.hosts import Host, hosts
from kermitbot.harness.latency_client import ClientLog, credits_by_the_rule
from kermitbot.harness.live_server import launch_server, stop_server, wait_for_port
from kermitbot.harness.nginx import nginx
from kermitbot.harness.postgres_cluster import temporary_cluster
from kermitbot.study.database import Database
from kermitbot.study.experiments import create_experiment
from kermitbot.study.models import Participant, Press, Run, SessionLease, Step
from tests.app.log_checks import replayed_credits, stored_credits

pytestmark = [pytest.mark.hosts, pytest.mark.browser, pytest.mark.slow]

NAME = "study.example.org"
ADDRESSES = {"proxy": "10.0.0.10", "app1": "10.0.0.11", "app2": "10.0.0.12", "db": "10.0.0.20"}
SERVERS = ("app1", "app2")
PORT = 8000
TRAINING_STEPS = 40
NEWCOMERS = 2
PASSWORD = "deployment test password"
SHARE_TOLERANCE = 1e-5


@dataclass
class Deployment:
    net: dict[str, Host]
    database_url: str
    servers: dict[str, subprocess.Popen[bytes]]
    ca: trustme.CA
    spki: str
    """The certificate's public key, as Chromium is told to trust it."""
    printed: dict[str, str] = field(default_factory=dict)

    def https(self) -> httpx.Client:
        """A client of the proxy, trusting the test's certificate authority only."""
        context = ssl.create_default_context()
        self.ca.configure_trust(context)
        return httpx.Client(base_url=f"https://{ADDRESSES['proxy']}", verify=context)


def spki_hash(certificate_pem: bytes) -> str:
    """base64(SHA-256(SubjectPublicKeyInfo)): what ``--ignore-certificate-errors-spki-list``
    takes, so Chromium trusts this one key and checks everything else of TLS as usual."""
    certificate = x509.load_pem_x509_certificate(certificate_pem)
    spki = certificate.public_key().public_bytes(Encoding.DER, PublicFormat.SubjectPublicKeyInfo)
    return base64.b64encode(hashlib.sha256(spki).digest()).decode()


def conditions(steps: int) -> list[ConditionSpec]:
    spec = RunSpec(TaskSpec(), LearnerConfig(gamma=0.99), StopRule(steps, 10))
    return [ConditionSpec("vi-0.99", spec)]


@pytest.fixture(scope="module")
def deployment() -> Iterator[Deployment]:
    ca = trustme.CA()
    certificate = ca.issue_cert(NAME, ADDRESSES["proxy"])
    chain = b"".join(blob.bytes() for blob in certificate.cert_chain_pems)
    key = certificate.private_key_pem.bytes()
    with (
        hosts(ADDRESSES) as net,
        temporary_cluster(5432, ADDRESSES["db"], net["db"].launcher) as cluster,
    ):
        db = prepare_database(Settings(database_url=cluster.url, admin_password=PASSWORD))
        with db.transaction() as session:
            create_experiment(
                session, "deploy", conditions(TRAINING_STEPS), name="Deploy", completion_code="TLS"
            )
            create_experiment(session, "limits", conditions(5), name="Limits")
        db.dispose()
        settings = {
            "public_url": f"https://{NAME}",
            "step_ms": "200",
            "practice_steps": "5",
            "lease_ttl_s": "3",
            "newcomers_per_address": str(NEWCOMERS),
            "metrics_allow": "10.0.0.1",
            "admin_password": PASSWORD,
        }
        servers = {
            name: launch_server(
                cluster.url,
                PORT,
                settings,
                host=ADDRESSES[name],
                launcher=net[name].launcher,
                environment={"FORWARDED_ALLOW_IPS": ADDRESSES["proxy"]},
            )
            for name in SERVERS
        }
        deployed = Deployment(net, cluster.url, servers, ca, spki_hash(chain))
        try:
            for name, process in servers.items():
                wait_for_port(process, PORT, timeout=60, host=ADDRESSES[name])
            proxy = net["proxy"].launcher
            with nginx(chain, key, launcher=proxy, ready=(ADDRESSES["proxy"], 443)):
                yield deployed
        finally:
            for name, process in servers.items():
                deployed.printed[name] = stop_server(process)


def metrics_of(text: str) -> dict[str, float]:
    return {
        s.name + json.dumps(s.labels, sort_keys=True): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


def enter(client: httpx.Client, slug: str, pid: str, **headers: str) -> httpx.Response:
    params = {"PROLIFIC_PID": pid, "STUDY_ID": "deploy", "SESSION_ID": pid}
    return client.get(f"/study/{slug}", params=params, headers=headers)


def test_the_newcomer_limit_counts_the_address_nginx_forwards_and_no_other(
    deployment: Deployment,
) -> None:
    with deployment.https() as proxy:
        admitted = [enter(proxy, "limits", f"w{i}").status_code for i in range(NEWCOMERS)]
        assert admitted == [303] * NEWCOMERS  # on to their consent pages
        # another newcomer from this address, claiming another through the proxy: refused
        spoofed = enter(proxy, "limits", "w-spoof", **{"X-Forwarded-For": "203.0.113.9"})
        assert spoofed.status_code == 200 and "/p/" not in spoofed.headers.get("location", "")
    # and straight to a server, from outside the proxy: the header is not believed
    with httpx.Client(base_url=f"http://{ADDRESSES['app1']}:{PORT}") as direct:
        outside = enter(direct, "limits", "w-direct", **{"X-Forwarded-For": "203.0.113.10"})
        assert outside.status_code == 200 and "location" not in outside.headers
    # a newcomer from another address (the database's host) is admitted: the limit is per
    # address, not for everyone
    probe = (
        "import httpx, sys; r = httpx.get(sys.argv[1], verify=sys.argv[2], params="
        "{'PROLIFIC_PID': 'w-db', 'STUDY_ID': 'deploy', 'SESSION_ID': 'w-db'}); "
        "print(r.status_code)"
    )
    with deployment.ca.cert_pem.tempfile() as ca_file:
        url = f"https://{ADDRESSES['proxy']}/study/limits"
        other = subprocess.run(
            [*deployment.net["db"].launcher, sys.executable, "-c", probe, url, ca_file],
            capture_output=True,
            text=True,
        )
    assert other.stdout.strip() == "303", other.stderr
    db = Database(deployment.database_url)
    with db.session() as session:
        pids = set(session.scalars(select(Participant.prolific_pid)))
    db.dispose()
    assert pids >= {"w0", "w1", "w-db"} and not pids & {"w-spoof", "w-direct"}


@dataclass
class PageLog:
    """What the page sent and was acknowledged, as Chromium's websocket frames show it."""

    sent: list[dict[str, Any]] = field(default_factory=list)
    received: list[dict[str, Any]] = field(default_factory=list)

    def training(self) -> ClientLog:
        log = ClientLog()
        for message in self.sent:
            if message.get("phase") != "training":
                continue
            kind = message["type"]
            if kind == "shown":
                assert log.shown.setdefault(message["step"], message["t"]) == message["t"]
            elif kind == "press":
                entry = (message["t"], message["value"])
                assert log.presses.setdefault(message["seq"], entry) == entry
            elif kind == "stopped":
                log.stopped = log.stopped if log.stopped is not None else message["t"]
        return log

    def acknowledged_presses(self) -> set[int]:
        return {m["seq"] for m in self.received if m["type"] == "ack" and "seq" in m}


def owner_of(database_url: str, token: str) -> tuple[str, int]:
    """The server (by name) whose lease holds the participant's session, and its epoch."""
    db = Database(database_url)
    with db.session() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant is not None
        lease = session.get(SessionLease, participant.id)
        assert lease is not None
    db.dispose()
    name = next(n for n in SERVERS if f":{ADDRESSES[n]}:{PORT}/" in lease.owner)
    return name, lease.epoch


def test_a_participant_over_https_goes_on_through_nginx_when_their_server_dies(
    deployment: Deployment,
) -> None:
    from playwright.sync_api import expect, sync_playwright

    frames = PageLog()
    args = [
        *CHROMIUM_ARGS,
        f"--host-resolver-rules=MAP {NAME} {ADDRESSES['proxy']}",
        f"--ignore-certificate-errors-spki-list={deployment.spki}",
    ]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=args)
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        def watch(ws: Any) -> None:
            ws.on("framesent", lambda payload: frames.sent.append(json.loads(payload)))
            ws.on("framereceived", lambda payload: frames.received.append(json.loads(payload)))

        page.on("websocket", watch)
        page.goto(f"http://{NAME}/study/deploy?PROLIFIC_PID=tls-worker&STUDY_ID=s&SESSION_ID=x")
        assert page.url.startswith(f"https://{NAME}/p/")  # port 80 sent it to https
        token = page.url.rsplit("/", 1)[-1]
        consent_and_read_the_instructions(page)
        expect(page.locator("#overlay-title")).to_have_text("Driving practice")
        page.click("#start")
        expect(page.locator("#connection")).to_have_text("connected")
        drive_to_the_water_twice(page)
        expect(page.locator("#overlay-title")).to_have_text("Practice training", timeout=15_000)
        page.click("#start")
        expect(page.locator("#overlay-title")).to_have_text("Training", timeout=15_000)
        page.click("#start")
        robot, steps_seen = page.locator("#robot"), 0

        def press_while_steps(count: int) -> None:
            nonlocal steps_seen
            for _ in range(count):
                page.keyboard.press("/" if steps_seen % 3 else "z")
                page.wait_for_timeout(210)
                steps_seen += 1

        press_while_steps(12)
        owner, epoch = owner_of(deployment.database_url, token)
        cell_before = robot.get_attribute("data-cell")
        deployment.servers[owner].kill()  # SIGKILL: no shutdown, its lease not let go
        killed_at = time.monotonic()
        expect(page.locator("#connection")).not_to_have_text("connected", timeout=10_000)
        expect(page.locator("#connection")).to_have_text("connected", timeout=30_000)
        resumed_after = time.monotonic() - killed_at
        survey = page.locator("textarea[name=strategy]")
        while not survey.is_visible():
            press_while_steps(1)
            assert steps_seen < 150, "training never ended"
        survey.fill("I rewarded moves towards the water.")
        page.check("input[name=learning][value='4']")
        page.click("#submit-survey")
        expect(page.locator("#completion-code")).to_have_text("TLS")
        assert errors == []
        browser.close()
    assert cell_before is not None
    assert resumed_after > 3.0 * 0.5  # not before the dead process's lease (3 s) ran out

    survivor = next(n for n in SERVERS if n != owner)
    new_owner, new_epoch = owner_of(deployment.database_url, token)
    assert (new_owner, new_epoch) == (survivor, epoch + 1)
    page_log = frames.training()
    assert len(page_log.shown) == TRAINING_STEPS and page_log.stopped is not None
    db = Database(deployment.database_url)
    with db.session() as session:
        participant = session.scalar(select(Participant).where(Participant.token == token))
        assert participant is not None and participant.stage == "complete"
        run = session.scalar(
            select(Run).where(Run.participant_id == participant.id, Run.phase == "training")
        )
        assert run is not None and run.end_reason == "steps"
        steps = session.execute(select(Step.index, Step.shown_time).where(Step.run_id == run.id))
        # every step once, shown at the time the page says
        assert {index: t for index, t in steps} == page_log.shown
        presses = {
            p.seq: (p.participant_time, p.value)
            for p in session.scalars(select(Press).where(Press.run_id == run.id))
        }
        # nothing acknowledged is lost, nor anything else the page sent
        assert frames.acknowledged_presses() >= page_log.presses.keys()
        assert presses == page_log.presses
        assert run.end_participant_time == page_log.stopped
        expected = {k: v for k, v in credits_by_the_rule(page_log).items() if v > SHARE_TOLERANCE}
        stored = {k: v for k, v in stored_credits(session, run).items() if v > SHARE_TOLERANCE}
        assert stored.keys() == expected.keys()
        assert stored == pytest.approx(expected, abs=SHARE_TOLERANCE)
        assert replayed_credits(session, run) == stored_credits(session, run)
    db.dispose()

    # the operator scrapes the survivor at its own address; the proxy never serves metrics
    with httpx.Client(base_url=f"http://{ADDRESSES[survivor]}:{PORT}") as direct:
        scraped = metrics_of(direct.get("/metrics").text)
    assert scraped["kermitbot_step_send_lateness_seconds_count{}"] > 0
    assert 'kermitbot_live_sessions{"phase": "training"}' in scraped
    with deployment.https() as proxy:
        assert proxy.get("/metrics").status_code == 404
