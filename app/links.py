"""Links out of the study: where a finished participant is sent. Only ``https`` links to the
recruiting platforms' hosts (or hosts the operator lists) are followed: a completion URL or
an MTurk ``turkSubmitTo`` is never a ``javascript:`` link, nor a page of another site that a
crafted study link could send a participant's assignment to."""

from __future__ import annotations

from urllib.parse import urlsplit

MTURK_HOSTS = ("www.mturk.com", "workersandbox.mturk.com")
"""Where MTurk's ``turkSubmitTo`` may point: the live site and its sandbox."""
PLATFORM_HOSTS = ("app.prolific.com", *MTURK_HOSTS)


class UnsafeLinkError(ValueError):
    pass


def checked_link(url: str, hosts: tuple[str, ...] | list[str]) -> str:
    """``url`` if it is an ``https`` link to one of ``hosts`` (no user name or password in
    it); else ``UnsafeLinkError`` saying why."""
    parts = urlsplit(url.strip())
    if parts.scheme.lower() != "https":
        raise UnsafeLinkError(f"{url!r}: only https links are followed")
    host = (parts.hostname or "").lower()
    if parts.username is not None or parts.password is not None or host not in hosts:
        raise UnsafeLinkError(f"{url!r}: the host must be one of {', '.join(hosts)}")
    return url.strip()


def safe_link(url: str | None, hosts: tuple[str, ...] | list[str]) -> str | None:
    """``url`` if it passes ``checked_link``, else None."""
    if url is None:
        return None
    try:
        return checked_link(url, hosts)
    except UnsafeLinkError:
        return None
