"""Consent texts per experiment: Markdown shown safely, versioned on every change, and each
participant's record holding the version and the SHA-256 of exactly the text their page
showed."""

from __future__ import annotations

import hashlib
import re

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.consent import FIELDS, Consent, edited, markdown
from kermitbot.study.models import AuditEntry
from tests.app.consent_pages import shown_consent

from .factories import create_short_experiment, enter, log_in, participant, services

FILLED = {
    "consent_researcher": "Dr. **Ada** Example, Example University",
    "consent_contact": "[ada@example.org](mailto:ada@example.org)",
    "consent_ethics": "Example IRB, approval 2026-042",
    "consent_pay": "£2.50 on completion",
    "consent_retention": "Kept for 10 years; ask us to delete yours <script>alert(1)</script>",
}


def test_markdown_is_rendered_and_html_in_it_is_shown_as_text() -> None:
    html = str(markdown("**bold** <script>alert(1)</script> [x](javascript:alert(1))"))
    assert "<strong>bold</strong>" in html
    assert "<script" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "javascript:" not in html.replace("[x](javascript:alert(1))", "")
    assert 'href="javascript' not in html


def test_an_edit_is_a_new_version_only_when_a_text_changes() -> None:
    first = edited(Consent(), {"researcher": "Ada", "unknown": "ignored"})
    assert first == Consent({"researcher": "Ada"}, 1)
    assert edited(first, {"researcher": "Ada\r\n"}) is first  # the same words
    assert edited(first, {"researcher": "Ada Lovelace"}).version == 2
    required = [f.label for f in FIELDS if f.required]
    assert first.missing() == required[1:]
    assert first.text("contact").startswith("[")  # the placeholder says what belongs there


def test_the_admin_edits_the_consent_and_each_participant_keeps_what_they_agreed_to(
    client: TestClient,
) -> None:
    create_short_experiment(client)
    csrf = log_in(client)
    page = client.get("/admin/experiments/short").text
    assert 'id="consent-missing"' in page and "Who runs this study" in page
    token = enter(client, "short")
    before = client.get(f"/p/{token}").text
    assert "fill in on the admin page" in before

    saved = client.post("/admin/experiments/short/settings", data={"csrf": csrf, **FILLED})
    assert saved.status_code == 200
    page = client.get("/admin/experiments/short").text
    assert 'id="consent-missing"' not in page and "version 1" in page
    with services(client).db.session() as db:
        entry = db.scalars(select(AuditEntry).where(AuditEntry.action == "settings-changed")).all()
        assert entry[-1].detail["consent version"] == [0, 1]

    # the page that was open shows version 0: agreeing to it sends the participant back
    refused = client.post(
        f"/p/{token}/consent", data={"agree": "yes", "version": "0"}, follow_redirects=False
    )
    assert refused.headers["location"].endswith("?changed=1")
    shown = client.get(refused.headers["location"]).text
    assert 'id="consent-changed"' in shown
    text = shown_consent(shown)
    assert "<strong>Ada</strong>" in text and "&lt;script&gt;" in text and "<script>" not in text
    assert 'href="mailto:ada@example.org"' in text
    with services(client).db.session() as db:
        assert participant(db, token).stage == "consent"

    client.post(f"/p/{token}/consent", data={"agree": "yes", "version": "1"})
    with services(client).db.session() as db:
        agreed = participant(db, token)
        assert agreed.stage == "instructions" and agreed.consent_version == 1
        assert agreed.consent_sha256 == hashlib.sha256(text.encode()).hexdigest()

    # the admin's preview is the same text, with the form switched off
    preview = client.get("/admin/experiments/short/consent-preview").text
    assert shown_consent(preview) == text and re.search(r"<form[^>]* inert", preview)


def test_the_instructions_note_appears_on_the_last_instructions_page(client: TestClient) -> None:
    create_short_experiment(client)
    csrf = log_in(client)
    note = "Please *do not* use a phone."
    client.post(
        "/admin/experiments/short/settings",
        data={"csrf": csrf, "consent_instructions_note": note},
    )
    token = enter(client, "short")
    client.post(f"/p/{token}/consent", data={"agree": "yes"})
    last = client.get(f"/p/{token}/instructions/4").text
    assert "Please <em>do not</em> use a phone." in last
    assert "Please <em>do not</em>" not in client.get(f"/p/{token}/instructions/3").text
