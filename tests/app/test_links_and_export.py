"""Links out of the study are safe, and the CSV export cannot carry a formula."""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from analysis.data import load_from_export
from app.links import MTURK_HOSTS, UnsafeLinkError, checked_link, safe_link
from kermitbot.study.models import Experiment, SurveyAnswer

from .factories import create_short_experiment, enter, log_in, participant, services

HOSTS = ["app.prolific.com", *MTURK_HOSTS]


@pytest.mark.parametrize(
    "url",
    [
        "javascript:alert(1)",
        "http://app.prolific.com/submissions/complete",  # not https
        "https://evil.example/complete",
        "https://app.prolific.com.evil.example/",
        "https://user:pw@app.prolific.com/",
        "data:text/html,hi",
        "//app.prolific.com/x",
    ],
)
def test_unsafe_links_are_refused(url: str) -> None:
    with pytest.raises(UnsafeLinkError):
        checked_link(url, HOSTS)
    assert safe_link(url, HOSTS) is None


def test_platform_links_pass() -> None:
    url = "https://app.prolific.com/submissions/complete?cc=AB12"
    assert checked_link(url, HOSTS) == url
    assert safe_link("https://workersandbox.mturk.com", MTURK_HOSTS) is not None


def test_the_admin_cannot_set_an_unsafe_completion_url(client: TestClient) -> None:
    csrf = log_in(client)
    form = {"csrf": csrf, "preset": "local-bias", "slug": "lb", "completion_url": "javascript:x"}
    response = client.post("/admin/experiments", data=form)
    assert response.status_code == 400 and "https" in response.text
    good = {**form, "completion_url": "https://app.prolific.com/submissions/complete?cc=Z"}
    assert client.post("/admin/experiments", data=good).status_code == 200
    bad = {"csrf": csrf, "completion_url": "https://evil.example/"}
    assert client.post("/admin/experiments/lb/settings", data=bad).status_code == 400
    with services(client).db.session() as db:
        stored = db.scalar(select(Experiment.completion_url).where(Experiment.slug == "lb"))
        assert stored == good["completion_url"]


def test_a_crafted_submit_url_never_receives_the_assignment(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(
        client,
        "short",
        workerId="W9",
        assignmentId="A9",
        hitId="H9",
        turkSubmitTo="https://evil.example",
    )
    with services(client).db.transaction() as db:
        participant(db, token).stage = "survey"
    done = client.post(f"/p/{token}/survey", data={}).text
    assert "evil.example" not in done
    assert 'action="https://www.mturk.com/mturk/externalSubmit"' in done


def test_an_unsafe_url_stored_earlier_is_not_followed(client: TestClient) -> None:
    create_short_experiment(client)
    with services(client).db.transaction() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None
        experiment.completion_url = "javascript:alert(document.cookie)"
    token = enter(client, "short", PROLIFIC_PID="p-js")
    with services(client).db.transaction() as db:
        participant(db, token).stage = "survey"
    done = client.post(f"/p/{token}/survey", data={}).text
    assert "javascript:" not in done
    assert "https://app.prolific.com/submissions/complete?cc=C0DE42" in done


FORMULAS = ['=HYPERLINK("https://evil.example")', "+1+1", "-2+3", "@SUM(A1)", "\tx", "'quoted"]


def test_text_cells_are_escaped_and_read_back_exactly(client: TestClient, tmp_path: Path) -> None:
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="p-csv")
    with services(client).db.transaction() as db:
        who = participant(db, token)
        who.stage = "complete"
        who.user_agent = FORMULAS[0]
        for n, text in enumerate(FORMULAS):
            db.add(SurveyAnswer(participant_id=who.id, question=f"q{n}", answer=text))
    log_in(client)
    bundle = zipfile.ZipFile(io.BytesIO(client.get("/admin/experiments/short/export.zip").content))
    answers = list(csv.DictReader(io.StringIO(bundle.read("short/survey_answers.csv").decode())))
    assert [a["answer"] for a in answers] == ["'" + text for text in FORMULAS]
    people = list(csv.DictReader(io.StringIO(bundle.read("short/participants.csv").decode())))
    assert people[0]["user_agent"] == "'" + FORMULAS[0]
    bundle.extractall(tmp_path)
    tables = load_from_export(tmp_path / "short")
    assert [a["answer"] for a in tables["survey_answers"]] == FORMULAS
    assert tables["participants"][0]["user_agent"] == FORMULAS[0]
