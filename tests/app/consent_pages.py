"""The consent text as a participant's page shows it."""

from __future__ import annotations


def shown_consent(page: str) -> str:
    """The consent text exactly as the page's HTML holds it."""
    start = page.index('<div id="consent-shown">') + len('<div id="consent-shown">')
    return page[start : page.index("</div>\n  ", page.rindex("consent-text"))]
