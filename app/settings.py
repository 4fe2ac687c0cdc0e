"""The server's one configuration class: environment variables (``KERMITBOT_*``) and ``.env``."""

from __future__ import annotations

import os
from functools import lru_cache
from ipaddress import IPv4Network, IPv6Network, ip_network
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from agent.timing import EPISODE_END_PAUSE_S, STEP_S


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="KERMITBOT_", env_file=".env", extra="ignore")

    database_url: str = "sqlite:///kermitbot.db"
    """SQLAlchemy URL; SQLite file by default, ``postgresql+psycopg://…`` for PostgreSQL."""
    host: str = "127.0.0.1"
    port: int = 8000
    public_url: str = ""
    """Base URL participants reach (for printed and copied links); default http://host:port."""
    secret_key: str = ""
    """Keys the worker-id hash. Empty: a random key is made once and kept in the database."""
    step_ms: int = Field(default=round(1000 * STEP_S), ge=1)
    """The agent takes one step every ``step_ms`` milliseconds (the papers: 800). After a move
    into the water or the pit the next follows two periods and a 1 s pause later
    (``agent.timing``)."""
    episode_end_pause_ms: float = Field(default=1000 * EPISODE_END_PAUSE_S, ge=0)
    """The pause after a move into the water or the pit, besides its two ticks (the study's
    code: 1,000 ms; ``agent.timing``)."""
    abandon_after_s: float = Field(default=300.0, gt=0)
    """A run paused this long (socket gone or page hidden) is abandoned, its slot released."""
    stop_wait_s: float = Field(default=5.0, gt=0)
    """After a run's last step has had its interval the server asks the page to stop and
    waits this long for its answer (the time it stopped, when the run ends for credit). A page
    that does not answer (gone, or reconnecting for longer) has its run ended at the latest
    participant time it reported (``docs/protocol.md``, Timing)."""
    step_lead_ms: float = Field(default=60.0, ge=0)
    """Each step is chosen and committed this long before it is due, then sent exactly when
    due (at most half a step). A key press arriving in that window counts from the next step
    on, as if the network were this much slower; it is never lost or mis-credited."""
    planner_threads: int = Field(default_factory=lambda: os.cpu_count() or 2, ge=1)
    """Threads that run aVI-TAMER's planning off the event loop (default: one per core)."""
    switch_interval_ms: float = Field(default=1.0, gt=0)
    """How long a server process's thread may hold the interpreter while another waits
    (``sys.setswitchinterval``; CPython's default is 5 ms). A planning thread back from its
    kernel may wait this long for the busy event loop to let it go on: a short interval keeps
    both cores planning under load."""
    practice_steps: int | None = Field(default=None, ge=1)
    """Steps of every experiment's practice run, instead of the length the experiment stored
    (``agent.presets.PRACTICE_RUN``: 60); for demonstrations and tests."""
    control_goals: int = Field(default=2, ge=1)
    """How often the participant drives the robot to the water in the control period."""
    completion_hosts: list[str] = Field(
        default_factory=lambda: ["app.prolific.com", "www.mturk.com", "workersandbox.mturk.com"]
    )
    """Hosts an experiment's completion redirect URL may lead to (``https`` only; a JSON list,
    e.g. to add a university's survey host)."""
    allowed_origins: list[str] = Field(default_factory=list)
    """Sites besides this server's own (its public URL, or the host a page asked for) whose
    pages may open its websockets, e.g. ``["https://study.example.org"]``."""
    max_message_bytes: int = Field(default=4096, ge=256)
    """Websocket messages larger than this are refused (and recorded)."""
    newcomers_per_address: int = Field(default=30, ge=1)
    """New participants one network address may start in one experiment per
    ``newcomer_window_s`` (a lab's shared address needs more: raise it for lab studies)."""
    newcomer_window_s: float = Field(default=3600.0, gt=0)
    max_body_bytes: int = Field(default=262144, ge=4096)
    """HTTP request bodies larger than this are refused (413) before they are read whole: the
    largest form, the survey, holds a few answers of at most 4,000 characters."""
    max_frame_bytes: int = Field(default=65536, ge=1024)
    """A websocket frame larger than this closes its connection as it is read (the page
    reconnects): no frame is ever buffered whole beyond it."""
    max_messages_per_s: float = Field(default=60.0, gt=0)
    """Per participant, whichever connection; a held key auto-repeats about 30 times a
    second. Beyond this (with a burst of twice as many) messages are dropped, counted and
    recorded, never credited; the page sends again what was not acknowledged."""
    group_commit_ms: float = Field(default=2.0, ge=0)
    """The recorder waits this long to gather rows from many sessions into one commit; a
    longer wait delays every press's acknowledgement by as much."""
    gc_full_every_s: float = Field(default=600.0, gt=0)
    """A busy server process collects its oldest generation of objects this often (and at
    once whenever no participant is live); each such collection pauses every session
    (``app.collector``)."""
    lease_ttl_s: float = Field(default=15.0, gt=0)
    """How long a server process's hold on a live session lasts unrenewed: after a process
    dies, its participants can resume on another process sharing the database this much later."""
    admin_username: str = "admin"
    """The first admin account's name, created at first start if there is none."""
    admin_password: str = ""
    """Its password; if empty, a one-time password is generated and printed at first start."""
    admin_session_hours: float = Field(default=12.0, gt=0)
    login_attempts: int = Field(default=5, ge=1)
    """Login attempts checked per address and name within a window of ``login_window_s``
    (counted in the database, for every server process; a success starts afresh)."""
    login_window_s: float = Field(default=900.0, gt=0)
    demo_study: bool = True
    """On first start with an empty database, create the ``demo`` study."""
    metrics_allow: str = ""
    """Addresses and networks (comma-separated, e.g. ``10.0.0.5,192.168.1.0/24``) that may
    read ``/metrics`` without logging in, as the server sees them: behind a proxy, the
    forwarded address. Empty: only a logged-in admin may (``docs/deployment.md``, Metrics)."""
    log_format: Literal["text", "json"] = "text"
    """``json``: the server logs one JSON object a line (for a log collector)."""

    @field_validator("metrics_allow")
    @classmethod
    def _addresses(cls, value: str) -> str:
        networks_of(value)  # a mistake is told at start, not at the first scrape
        return value

    @property
    def metrics_networks(self) -> list[IPv4Network | IPv6Network]:
        return networks_of(self.metrics_allow)

    @property
    def base_url(self) -> str:
        return self.public_url.rstrip("/") or f"http://{self.host}:{self.port}"

    @property
    def local_links_notice(self) -> str | None:
        """What to tell the experimenter when recruitment links name this machine only."""
        if self.public_url:
            return None
        return (
            f"KERMITBOT_PUBLIC_URL is not set, so recruitment links start with {self.base_url}, "
            "which only this machine can open. Set it to the address participants reach "
            "(docs/deployment.md) before recruiting."
        )


def networks_of(addresses: str) -> list[IPv4Network | IPv6Network]:
    """``10.0.0.5, 192.168.1.0/24`` as networks (an address is a network of one)."""
    try:
        return [ip_network(a.strip(), strict=False) for a in addresses.split(",") if a.strip()]
    except ValueError as error:
        raise ValueError(f"not an address or network: {error}") from None


@lru_cache
def get_settings() -> Settings:
    return Settings()
