"""Screenshots of every participant page and of the admin's experiment page, at the screen
sizes participants and experimenters use, from a real server and Debian's Chromium:

    python -m kermitbot.harness.screenshots OUT_DIR [--language de]
        [--size 1366x768 --size 1920x1080]

Each page is saved as OUT_DIR/<width>x<height>/<nn>-<page>.png, to be looked at after a
change to the pages (the browser tests check what can be checked automatically)."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from sqlalchemy import select

from app.main import prepare_database
from app.settings import Settings
from kermitbot.harness.browser import drive_to_the_water_twice, launch
from kermitbot.harness.live_server import live_server
from kermitbot.study.database import Database
from kermitbot.study.models import Experiment

PASSWORD = "screenshot admin password"


def participant_pages(page: Any, base: str, out: Path, pid: str) -> None:
    def shot(name: str) -> None:
        page.screenshot(path=str(out / f"{len(list(out.glob('[0-9]*.png'))):02d}-{name}.png"))

    page.goto(f"{base}/study/demo?PROLIFIC_PID={pid}&STUDY_ID=st&SESSION_ID=se")
    shot("consent")
    page.check("input[name=agree]")
    page.click("button[type=submit]")
    for n in range(1, 5):
        page.wait_for_load_state()
        shot(f"instructions-{n}")
        page.click("#next" if n < 4 else "#begin")
    page.locator("#start").wait_for()
    shot("driving-practice-start")
    page.click("#start")
    drive_to_the_water_twice(page)
    page.locator("#journey li.current[data-stage=practice]").wait_for(timeout=10_000)
    shot("practice-start")
    page.click("#start")
    page.wait_for_timeout(900)
    page.keyboard.press("/")
    page.wait_for_timeout(60)
    shot("practice-reward-acknowledged")
    page.locator("#journey li.current[data-stage=training]").wait_for(timeout=30_000)
    page.click("#start")
    page.wait_for_timeout(1500)
    shot("training")
    page.locator("textarea[name=strategy]").wait_for(timeout=120_000)
    shot("survey")
    page.click("#submit-survey")
    page.locator("#completion-code").wait_for()
    shot("complete")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--language", default="en")
    parser.add_argument("--size", action="append", default=[])
    args = parser.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.size or ["1366x768", "1920x1080"]]
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as scratch:
        url = f"sqlite:///{scratch}/screens.db"
        prepare_database(Settings(database_url=url, admin_password=PASSWORD)).dispose()
        db = Database(url)
        with db.transaction() as session:
            demo = session.scalar(select(Experiment).where(Experiment.slug == "demo"))
            assert demo is not None
            demo.settings = {**demo.settings, "language": args.language}
            for condition in demo.conditions:  # a short training: the pages are what is shown
                spec = condition.run_spec
                condition.run_spec = {**spec, "stop": {**spec["stop"], "max_steps": 30}}
                condition.max_steps = 30
        db.dispose()
        env = {"step_ms": "200", "practice_steps": "8", "admin_password": PASSWORD}
        with live_server(url, **env) as base, sync_playwright() as p:
            browser = launch(p)
            for width, height in sizes:
                out = args.out / f"{width}x{height}"
                out.mkdir(parents=True, exist_ok=True)
                for old in out.glob("*.png"):
                    old.unlink()
                page = browser.new_page(viewport={"width": width, "height": height})
                participant_pages(page, base, out, f"shots-{width}")
                page.goto(f"{base}/admin/login")
                page.fill("input[name=username]", "admin")
                page.fill("input[name=password]", PASSWORD)
                page.click("#login")
                page.goto(f"{base}/admin/experiments/demo")
                page.wait_for_timeout(2500)  # the monitor's first refresh
                page.screenshot(path=str(out / "admin-experiment.png"))
                page.screenshot(path=str(out / "admin-experiment-full.png"), full_page=True)
                page.goto(f"{base}/admin")
                page.screenshot(path=str(out / "admin-index.png"))
                page.close()
            browser.close()
    print(f"screenshots in {args.out}")


if __name__ == "__main__":
    main()
