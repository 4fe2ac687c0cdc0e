"""Participant pages in the experiment's language: Jinja2's i18n extension, with Babel message
catalogues (``locale/<language>/LC_MESSAGES/messages.po``, read as they are: no compiled
files to keep in step). English is the source language. ``scripts/translations`` extracts the
messages and updates each catalogue."""

from __future__ import annotations

import gettext as gettext_module
import io
from contextvars import ContextVar
from functools import cache
from typing import Any

from babel.messages.mofile import write_mo
from babel.messages.pofile import read_po
from babel.support import Translations
from jinja2 import Environment

from kermitbot.study.files import ROOT

LANGUAGES: dict[str, str] = {"en": "English", "de": "Deutsch"}
"""The languages an experiment may choose, each by its own name."""
SOURCE_LANGUAGE = "en"
LOCALE_DIR = ROOT / "locale"
DOMAIN = "messages"


def N_(message: str) -> str:  # noqa: N802 (gettext's name for "mark, translate later")
    """Marks a message for the catalogue where it is declared; translated where shown."""
    return message


@cache
def translations(language: str) -> gettext_module.NullTranslations:
    """The catalogue of ``language`` (fuzzy entries left out, so they show in English)."""
    if language not in LANGUAGES:
        raise KeyError(f"unknown language {language!r}; known: {', '.join(LANGUAGES)}")
    if language == SOURCE_LANGUAGE:
        return gettext_module.NullTranslations()
    with (LOCALE_DIR / language / "LC_MESSAGES" / f"{DOMAIN}.po").open("rb") as po:
        catalog = read_po(po, locale=language, domain=DOMAIN)
    compiled = io.BytesIO()
    write_mo(compiled, catalog)
    compiled.seek(0)
    return Translations(compiled, domain=DOMAIN)


_current: ContextVar[str] = ContextVar("language", default=SOURCE_LANGUAGE)


def use_language(language: str) -> None:
    """The language pages rendered from here on in this request's context are shown in."""
    translations(language)  # refuses an unknown language here, not while rendering
    _current.set(language)


def current_language() -> str:
    return _current.get()


def gettext(message: str) -> str:
    return translations(_current.get()).gettext(message)


def ngettext(singular: str, plural: str, n: int) -> str:
    return translations(_current.get()).ngettext(singular, plural, n)


def install(environment: Environment) -> None:
    environment.add_extension("jinja2.ext.i18n")
    # a message is its words, not the template's line breaks (babel.cfg extracts it so too)
    environment.policies["ext.i18n.trimmed"] = True
    environment.install_gettext_callables(  # type: ignore[attr-defined]
        gettext, ngettext, newstyle=True
    )
    environment.globals["current_language"] = current_language


def language_of(settings: dict[str, Any]) -> str:
    """An experiment's language (``Experiment.settings["language"]``; English if unset)."""
    language = str(settings.get("language") or SOURCE_LANGUAGE)
    return language if language in LANGUAGES else SOURCE_LANGUAGE
