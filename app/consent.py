"""What an experiment tells its participants before they agree: who runs it, whom to contact,
its ethics approval, pay and data retention, set per experiment on the admin page as Markdown
(raw HTML is shown as text, never run), versioned, and hashed as shown so that each
participant's record says exactly what they agreed to."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

from markdown_it import MarkdownIt
from markupsafe import Markup

from kermitbot.study.i18n import N_


@dataclass(frozen=True)
class ConsentField:
    name: str
    label: str
    placeholder: str
    """Shown until the experimenter fills the field in: says what belongs there."""
    required: bool = True


FIELDS: tuple[ConsentField, ...] = (
    ConsentField(
        "researcher",
        N_("Who runs this study"),
        "[The researcher's name, role and institution: fill in on the admin page]",
    ),
    ConsentField(
        "contact",
        N_("Questions or concerns"),
        "[An e-mail address participants can write to: fill in on the admin page]",
    ),
    ConsentField(
        "ethics",
        N_("Ethics approval"),
        "[The board that approved the study and its approval number: fill in on the admin page]",
    ),
    ConsentField(
        "pay", N_("Payment"), "[What participants are paid, and when: fill in on the admin page]"
    ),
    ConsentField(
        "retention",
        N_("Your data"),
        "[How long the data are kept, who may see them, and how to withdraw: fill in on the "
        "admin page]",
    ),
    ConsentField("instructions_note", "A note on the last instructions page", "", required=False),
)
"""The consent page's parts an experimenter sets, in the order shown."""

_markdown = MarkdownIt("commonmark", {"html": False})


def markdown(text: str) -> Markup:
    """Markdown as HTML; raw HTML in it is escaped, unsafe links are refused."""
    return Markup(_markdown.render(text))


@dataclass(frozen=True)
class Consent:
    texts: dict[str, str] = field(default_factory=dict)
    """Markdown by field name; a missing or empty one shows its placeholder."""
    version: int = 0
    """Raised by one each time the experimenter saves a change."""

    def text(self, name: str) -> str:
        spec = next(f for f in FIELDS if f.name == name)
        return self.texts.get(name, "").strip() or spec.placeholder

    def sections(self) -> list[tuple[str, Markup]]:
        """(label, HTML) of each consent field, as the consent page shows them."""
        return [
            (f.label, markdown(self.text(f.name))) for f in FIELDS if f.name != "instructions_note"
        ]

    def instructions_note(self) -> Markup | None:
        note = self.texts.get("instructions_note", "").strip()
        return markdown(note) if note else None

    def missing(self) -> list[str]:
        """Labels of required fields still showing their placeholder."""
        return [f.label for f in FIELDS if f.required and not self.texts.get(f.name, "").strip()]

    def to_dict(self) -> dict[str, Any]:
        return {"texts": dict(self.texts), "version": self.version}


def consent_of(settings: dict[str, Any]) -> Consent:
    stored = settings.get("consent") or {}
    return Consent(dict(stored.get("texts", {})), int(stored.get("version", 0)))


def edited(consent: Consent, texts: dict[str, str]) -> Consent:
    """The consent after an edit: the next version if any text changed, else unchanged."""
    known = {f.name for f in FIELDS}
    cleaned = {k: v.replace("\r\n", "\n").strip() for k, v in texts.items() if k in known}
    if cleaned == {k: v for k, v in consent.texts.items() if k in known}:
        return consent
    return Consent(cleaned, consent.version + 1)


def digest(shown: str) -> str:
    """SHA-256 of the consent text exactly as the page showed it."""
    return hashlib.sha256(shown.encode("utf-8")).hexdigest()
