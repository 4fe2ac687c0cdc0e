"""The experimenter's day in a real headless Chromium: log in, create a local-bias experiment,
copy its Prolific link, let simulated bots take part, watch one live, download the data."""

from __future__ import annotations

import asyncio
import io
import json
import threading
import zipfile
from pathlib import Path

import pytest

from app.main import prepare_database
from app.settings import Settings
from kermitbot.clients.bots import BotResult, run_bots
from kermitbot.harness.live_server import live_server

pytestmark = pytest.mark.browser
CHROMIUM = "/usr/bin/chromium"
PASSWORD = "e2e admin password"


def test_admin_runs_a_study_in_chromium(tmp_path: Path) -> None:
    from playwright.sync_api import expect, sync_playwright

    url = f"sqlite:///{tmp_path / 'admin.db'}"
    prepare_database(Settings(database_url=url, admin_password=PASSWORD)).dispose()
    with live_server(url, step_ms="40", practice_steps="5") as base, sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        context = browser.new_context(
            accept_downloads=True, viewport={"width": 1280, "height": 900}
        )
        context.grant_permissions(["clipboard-read", "clipboard-write"], origin=base)
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        page.goto(f"{base}/admin")
        expect(page.locator("h1")).to_have_text("Log in")
        page.fill("input[name=username]", "admin")
        page.fill("input[name=password]", PASSWORD)
        page.click("#login")
        expect(page.locator("h1").first).to_have_text("Experiments")

        # every preset's name and title fit in the dropdown (its text is not cut off)
        fits = page.evaluate(
            """() => {
                 const select = document.getElementById("preset");
                 const style = getComputedStyle(select);
                 const context = document.createElement("canvas").getContext("2d");
                 context.font = `${style.fontSize} ${style.fontFamily}`;
                 const widest = Math.max(...[...select.options].map(
                   (o) => context.measureText(o.textContent).width));
                 return [widest, select.clientWidth];
               }"""
        )
        assert fits[0] + 40 <= fits[1], fits  # 40 px for the arrow and padding
        page.select_option("#preset", "local-bias")
        page.fill("#slug", "lb-e2e")
        page.click("#create-preset")
        expect(page.locator("#status")).to_have_text("open")
        # what an experimenter watches while recruiting comes first, in view
        monitor = page.locator("#sessions").bounding_box()
        links = page.locator("#link-prolific").bounding_box()
        assert monitor is not None and links is not None and monitor["y"] < links["y"]
        assert monitor["y"] < 900, "the live monitor is below the fold"
        page.click("#copy-prolific")
        copied = page.evaluate("navigator.clipboard.readText()")
        placeholders = (
            "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}"
        )
        assert copied == f"{base}/study/lb-e2e?{placeholders}"

        results: list[BotResult] = []
        bots = threading.Thread(
            target=lambda: results.extend(asyncio.run(run_bots(base, "lb-e2e", 3, seed=4)))
        )
        bots.start()
        watch_link = page.locator("#sessions a.watch").first
        expect(watch_link).to_be_visible(timeout=20_000)
        watch_link.click()
        robot = page.locator("#robot")
        expect(robot).to_be_attached(timeout=10_000)
        first = robot.get_attribute("transform")
        page.wait_for_function(
            "first => document.querySelector('#robot').getAttribute('transform') !== first",
            arg=first,
            timeout=10_000,
        )
        expect(page.locator("#presses li").first).to_be_visible(timeout=15_000)
        bots.join(timeout=120)
        assert len(results) == 3 and all(r.completed for r in results), results

        page.goto(f"{base}/admin/experiments/lb-e2e")
        expect(
            page.locator("#conditions tr[data-condition='VI-cont'] .completed")
        ).not_to_have_text("0", timeout=5_000)
        with page.expect_download() as download:
            page.click("#export-csv")
        bundle = zipfile.ZipFile(io.BytesIO(Path(download.value.path()).read_bytes()))
        assert "lb-e2e/steps.csv" in bundle.namelist()
        participants = bundle.read("lb-e2e/participants.csv").decode().splitlines()
        assert len(participants) == 1 + 3
        page.check("#report-simulated")
        page.click("#make-report")
        expect(page.locator("#report-download")).to_be_visible(timeout=90_000)
        with page.expect_download() as download:
            page.click("#report-download")
        report = zipfile.ZipFile(io.BytesIO(Path(download.value.path()).read_bytes()))
        results_json = json.loads(report.read("report/results.json"))
        assert sum(c["enrolled"] for c in results_json["conditions"].values()) == 3
        assert "report/figures/success_by_condition.png" in report.namelist()
        assert errors == []
        browser.close()
