"""Participant pages in the experiment's language: the catalogue template is up to date with
the sources, the German catalogue is complete and keeps every placeholder, and a German
experiment's pages are German."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from babel.messages.pofile import read_po
from fastapi.testclient import TestClient
from sqlalchemy import select

from kermitbot.study.files import ROOT
from kermitbot.study.i18n import LANGUAGES, LOCALE_DIR, SOURCE_LANGUAGE
from kermitbot.study.models import Experiment
from tests.app.consent_pages import shown_consent

from .factories import create_short_experiment, enter, log_in, participant, services, to_control

PLACEHOLDER = re.compile(r"\{\w+\}|%\(\w+\)s")


def catalogue(path: Path, language: str | None = None) -> dict[str, tuple[str, bool]]:
    """msgid → (msgstr, fuzzy)."""
    with path.open("rb") as f:
        messages = read_po(f, locale=language)
    return {m.id: (str(m.string), m.fuzzy) for m in messages if m.id and isinstance(m.id, str)}


def test_the_template_holds_every_message_of_the_sources(tmp_path: Path) -> None:
    fresh = tmp_path / "messages.pot"
    extract = [sys.executable, "-m", "babel.messages.frontend", "extract", "-F", "babel.cfg"]
    subprocess.run(
        [*extract, "-k", "N_", "-o", str(fresh), "."],
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    assert set(catalogue(fresh)) == set(catalogue(LOCALE_DIR / "messages.pot")), (
        "run scripts/translations"
    )


@pytest.mark.parametrize("language", [code for code in LANGUAGES if code != SOURCE_LANGUAGE])
def test_each_catalogue_translates_every_message_and_keeps_its_placeholders(language: str) -> None:
    wanted = set(catalogue(LOCALE_DIR / "messages.pot"))
    translated = catalogue(LOCALE_DIR / language / "LC_MESSAGES" / "messages.po", language)
    assert wanted <= set(translated)
    for message in wanted:
        text, fuzzy = translated[message]
        assert text and not fuzzy, message
        assert sorted(PLACEHOLDER.findall(text)) == sorted(PLACEHOLDER.findall(message)), message
        assert text.count("<strong>") == message.count("<strong>"), message


def test_a_german_experiment_shows_german_pages(client: TestClient) -> None:
    create_short_experiment(client)
    csrf = log_in(client)
    assert (
        client.post(
            "/admin/experiments/short/settings", data={"csrf": csrf, "language": "xx"}
        ).status_code
        == 400
    )
    client.post("/admin/experiments/short/settings", data={"csrf": csrf, "language": "de"})
    with services(client).db.session() as db:
        experiment = db.scalar(select(Experiment).where(Experiment.slug == "short"))
        assert experiment is not None and experiment.settings["language"] == "de"
    token = enter(client, "short")
    consent = client.get(f"/p/{token}").text
    assert '<html lang="de">' in consent
    assert "Einwilligung zur Teilnahme" in consent and "Teil 1 von 6" in consent
    assert "consent to take part" not in consent
    client.post(f"/p/{token}/consent", data={"agree": "yes", "version": "0"})
    with services(client).db.session() as db:
        agreed = participant(db, token)
        # what the participant agreed to is the German text their page showed
        shown = hashlib.sha256(shown_consent(consent).encode()).hexdigest()
        assert agreed.consent_sha256 == shown
    keys = client.get(f"/p/{token}/instructions/2").text
    assert "Ihre zwei Tasten" in keys and '<kbd data-code="Slash">/</kbd>' in keys
    to_control(client, token)
    task = client.get(f"/p/{token}").text
    texts = task.split('<script type="application/json" id="texts">', 1)[1].split("</script>")[0]
    assert json.loads(texts)["control_name"] == "Fahrübung"
    # English experiments are unchanged by the German one
    other = enter(client, "demo")
    assert "consent to take part" in client.get(f"/p/{other}").text
