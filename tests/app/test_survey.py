"""The survey is drawn from its questions as data, and an experiment asks what it was
created with."""

from __future__ import annotations

from fastapi.testclient import TestClient
from sqlalchemy import select

from kermitbot.study.models import Experiment, SurveyAnswer
from kermitbot.study.survey import MAX_ANSWER, SURVEY, Question

from .factories import create_short_experiment, enter, participant, services


def at_survey(client: TestClient, worker: str) -> str:
    token = enter(client, "short", PROLIFIC_PID=worker)
    with services(client).db.transaction() as db:
        participant(db, token).stage = "survey"
    return token


def stored_answers(client: TestClient) -> dict[str, str]:
    with services(client).db.session() as db:
        return dict(db.execute(select(SurveyAnswer.question, SurveyAnswer.answer)).all())


def test_the_page_asks_every_question_with_its_widget(client: TestClient) -> None:
    create_short_experiment(client)
    page = client.get(f"/p/{at_survey(client, 'w1')}").text
    for question in SURVEY:
        assert question.text in page
        if question.widget == "scale":
            for choice in question.choices:
                assert f'name="{question.key}" value="{choice}"' in page
        else:
            assert f'<textarea name="{question.key}"' in page


def test_answers_are_read_by_their_questions(client: TestClient) -> None:
    create_short_experiment(client)
    token = at_survey(client, "w2")
    long_text = "x" * (MAX_ANSWER + 50)
    form = {"strategy": long_text, "learning": "9", "problems": "none", "extra": "ignored"}
    client.post(f"/p/{token}/survey", data=form)
    answers = stored_answers(client)
    assert answers == {"strategy": "x" * MAX_ANSWER, "learning": "", "problems": "none"}


def test_an_experiment_asks_the_questions_it_was_created_with(client: TestClient) -> None:
    create_short_experiment(client)
    own = Question("enjoyed", "Did you enjoy it?", "scale", choices=("yes", "no"))
    with services(client).db.transaction() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None
        assert experiment.settings["survey"] == [q.to_dict() for q in SURVEY]
        experiment.settings = {**experiment.settings, "survey": [own.to_dict()]}
    token = at_survey(client, "w3")
    page = client.get(f"/p/{token}").text
    assert "Did you enjoy it?" in page and SURVEY[0].text not in page
    client.post(f"/p/{token}/survey", data={"enjoyed": "yes", "strategy": "not asked"})
    assert stored_answers(client) == {"enjoyed": "yes"}


def test_an_experiment_created_before_questions_were_stored_asks_todays(
    client: TestClient,
) -> None:
    create_short_experiment(client)
    with services(client).db.transaction() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None
        experiment.settings = {k: v for k, v in experiment.settings.items() if k != "survey"}
    page = client.get(f"/p/{at_survey(client, 'w4')}").text
    assert all(q.text in page for q in SURVEY)
