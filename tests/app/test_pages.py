"""The participant's pages: entry links, refusals, consent, instructions, survey, completion."""

from __future__ import annotations

import json
import re

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.flow import worker_hash
from app.live.protocol import CloseCode
from kermitbot.study.models import Experiment, Participant, Refusal, SessionEvent, SurveyAnswer

from .factories import create_short_experiment, enter, participant, services, to_control

PROLIFIC = {"PROLIFIC_PID": "pid-1", "STUDY_ID": "study-9", "SESSION_ID": "sess-3"}


def test_healthz(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}


def test_demo_study_exists_on_first_start(client: TestClient) -> None:
    with services(client).db.session() as db:
        demo = db.scalar(select(Experiment).where(Experiment.slug == "demo"))
        assert demo is not None and demo.preset == "continuing-task"
        assert len(demo.conditions) == 5
    assert client.get("/study/demo", follow_redirects=False).status_code == 303


def test_unknown_experiment_gets_a_friendly_404(client: TestClient) -> None:
    response = client.get("/study/nope", headers={"accept": "text/html"})
    assert response.status_code == 404 and "Study not found" in response.text
    assert client.get("/p/not-a-token", headers={"accept": "text/html"}).status_code == 404


def test_prolific_link_records_identifiers_and_hashes_the_worker(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC, extra="kept")
    assert len(token) >= 32
    with services(client).db.session() as db:
        p = participant(db, token)
        assert (p.platform, p.prolific_pid, p.study_id, p.session_id) == (
            "prolific",
            "pid-1",
            "study-9",
            "sess-3",
        )
        assert p.url_params == {**PROLIFIC, "extra": "kept"}
        assert p.worker_hash == worker_hash("test-key", "prolific", "pid-1")
        assert p.user_agent and p.stage == "consent"


def test_mturk_link_records_assignment_and_preview_shows_a_description(client: TestClient) -> None:
    create_short_experiment(client)
    preview = client.get("/study/short", params={"assignmentId": "ASSIGNMENT_ID_NOT_AVAILABLE"})
    assert "Accept the task" in preview.text
    token = enter(client, "short", workerId="W1", assignmentId="A1", hitId="H1")
    with services(client).db.session() as db:
        p = participant(db, token)
        assert (p.platform, p.worker_id, p.assignment_id, p.hit_id) == ("mturk", "W1", "A1", "H1")


def test_returning_worker_resumes_the_same_participant(client: TestClient) -> None:
    create_short_experiment(client)
    first = enter(client, "short", **PROLIFIC)
    to_control(client, first)
    client.cookies.clear()
    assert enter(client, "short", **PROLIFIC) == first
    with services(client).db.session() as db:
        assert db.scalar(select(func.count()).select_from(Participant)) == 1
        assert participant(db, first).stage == "control"


def test_completed_worker_is_told_politely_and_recorded(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC)
    with services(client).db.transaction() as db:
        participant(db, token).stage = "complete"
    response = client.get("/study/short", params=PROLIFIC)
    assert response.status_code == 200 and "already taken part" in response.text
    with services(client).db.session() as db:
        refusal = db.scalar(select(Refusal))
        assert refusal is not None and refusal.reason == "repeat"


def test_worker_from_another_experiment_of_the_same_study_is_refused(client: TestClient) -> None:
    create_short_experiment(client, "first", study="kermit-2026")
    create_short_experiment(client, "second", study="kermit-2026")
    create_short_experiment(client, "unrelated", study="other")
    enter(client, "first", **PROLIFIC)
    response = client.get("/study/second", params=PROLIFIC)
    assert "related study" in response.text
    enter(client, "unrelated", **PROLIFIC)  # a different study admits them
    with services(client).db.session() as db:
        reasons = db.scalars(select(Refusal.reason)).all()
        assert reasons == ["other-experiment"]


def test_paused_experiment_shows_a_friendly_page_to_newcomers(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC)
    with services(client).db.transaction() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None
        experiment.status = "paused"
    response = client.get("/study/short", params={"PROLIFIC_PID": "newcomer"})
    assert "not accepting participants" in response.text
    client.cookies.clear()
    assert enter(client, "short", **PROLIFIC) == token  # someone already in continues


def test_direct_link_resumes_by_cookie(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short")
    assert enter(client, "short") == token
    client.cookies.clear()
    assert enter(client, "short") != token


def test_consent_needs_the_box_ticked_and_is_recorded(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC)
    assert client.post(f"/p/{token}/consent", data={}).status_code == 400
    response = client.post(f"/p/{token}/consent", data={"agree": "yes"})
    assert "Meet Kermitbot" in response.text
    with services(client).db.session() as db:
        p = participant(db, token)
        assert p.stage == "instructions" and p.consented_at is not None


def test_each_instruction_page_is_recorded_and_mentions_the_essentials(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC)
    client.post(f"/p/{token}/consent", data={"agree": "yes"})
    texts = [client.get(f"/p/{token}/instructions/{n}").text for n in range(1, 5)]
    everything = " ".join(texts)
    for phrase in ("find the water as fast as possible", "reward", "punish", "arrow keys"):
        assert phrase in everything
    assert "black pit" not in everything
    assert "one step every 0.01 seconds" in everything  # the server's step period (10 ms here)
    assert client.get(f"/p/{token}/instructions/9").status_code == 404
    with services(client).db.session() as db:
        pages = db.scalars(
            select(SessionEvent.detail).where(SessionEvent.kind == "instruction-page")
        ).all()
        assert [d["page"] for d in pages] == [1, 1, 2, 3, 4]  # consent redirect shows page 1
    assert 'id="task"' in client.post(f"/p/{token}/instructions").text
    with services(client).db.session() as db:
        assert participant(db, token).stage == "control"


def finish(client: TestClient, token: str) -> None:
    with services(client).db.transaction() as db:
        participant(db, token).stage = "survey"


def test_survey_answers_are_saved_and_prolific_gets_code_and_redirect(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(client, "short", **PROLIFIC)
    finish(client, token)
    page = client.get(f"/p/{token}").text
    assert 'name="strategy"' in page
    done = client.post(
        f"/p/{token}/survey", data={"strategy": "reward good moves", "learning": "4"}
    ).text
    assert "C0DE42" in done
    assert "https://app.prolific.com/submissions/complete?cc=C0DE42" in done
    with services(client).db.session() as db:
        answers = dict(db.execute(select(SurveyAnswer.question, SurveyAnswer.answer)).all())
        assert answers == {"strategy": "reward good moves", "learning": "4", "problems": ""}
        assert participant(db, token).completed_at is not None


def test_mturk_completion_posts_back_to_the_submit_url(client: TestClient) -> None:
    create_short_experiment(client)
    token = enter(
        client,
        "short",
        workerId="W2",
        assignmentId="A2",
        hitId="H2",
        turkSubmitTo="https://workersandbox.mturk.com",
    )
    finish(client, token)
    done = client.post(f"/p/{token}/survey", data={}).text
    assert 'action="https://workersandbox.mturk.com/mturk/externalSubmit"' in done
    assert 'name="assignmentId" value="A2"' in done


def test_the_task_page_carries_the_servers_close_codes(client: TestClient) -> None:
    """The page's reconnection rule reads the close codes the server closes with."""
    create_short_experiment(client)
    token = enter(client, "short", PROLIFIC_PID="codes")
    to_control(client, token)
    page = client.get(f"/p/{token}").text
    found = re.search(r'<script type="application/json" id="protocol">(.*?)</script>', page)
    assert found is not None
    constants = json.loads(found.group(1))
    assert constants["close_codes"]["replaced"] == int(CloseCode.REPLACED) == 4000
    # after these the page must not reconnect; after "elsewhere" it must
    assert sorted(constants["final_close_codes"]) == [4000, 4001, 4100, 4403, 4404]
    assert CloseCode.ELSEWHERE not in constants["final_close_codes"]
