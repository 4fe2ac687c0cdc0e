"""Analysis reports generated on demand for the admin page, in a worker thread, with their
progress visible while they run."""

from __future__ import annotations

import secrets
import shutil
import tempfile
import threading
import time
from collections.abc import Iterable, Sized
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import Engine

T = TypeVar("T")
KEEP_JOBS = 20


@dataclass
class ReportJob:
    id: str
    slug: str
    state: str = "queued"  # queued, running, done, failed
    stage: str = "waiting"
    done_items: int = 0
    total_items: int = 0
    error: str | None = None
    folder: Path | None = None
    started: float = field(default_factory=time.time)

    def status(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "slug": self.slug,
            "state": self.state,
            "stage": self.stage,
            "done": self.done_items,
            "total": self.total_items,
            "error": self.error,
            "download": f"/admin/jobs/{self.id}/report.zip" if self.state == "done" else None,
        }

    def progress(self, items: Iterable[T], label: str) -> Iterable[T]:
        sized = items if isinstance(items, Sized) else list(items)
        self.stage, self.done_items, self.total_items = label, 0, len(sized)
        for item in sized:
            yield item
            self.done_items += 1


class ReportJobs:
    def __init__(self) -> None:
        self.jobs: dict[str, ReportJob] = {}
        self.lock = threading.Lock()

    def get(self, job_id: str) -> ReportJob | None:
        return self.jobs.get(job_id)

    def start(self, database: Engine, slug: str, include_simulated: bool) -> ReportJob:
        job = ReportJob(secrets.token_urlsafe(9), slug)
        with self.lock:
            self.jobs[job.id] = job
            for old in sorted(self.jobs.values(), key=lambda j: j.started)[:-KEEP_JOBS]:
                self.forget(old)
        threading.Thread(
            target=self.run, args=(job, database, include_simulated), daemon=True
        ).start()
        return job

    def forget(self, job: ReportJob) -> None:
        self.jobs.pop(job.id, None)
        if job.folder is not None:
            shutil.rmtree(job.folder, ignore_errors=True)

    def run(self, job: ReportJob, database: Engine, include_simulated: bool) -> None:
        from analysis.analyze import analyze
        from analysis.data import load_from_db
        from analysis.report import write_report

        job.state = "running"
        try:
            job.stage = "loading the data"
            tables = load_from_db(database, job.slug, for_analysis=True)
            # one process: forking a server that runs threads and an event loop is unsafe
            analysis = analyze(tables, include_simulated, job.progress, workers=1)
            job.stage = "writing the report and figures"
            folder = Path(tempfile.mkdtemp(prefix=f"kermitbot-report-{job.slug}-"))
            write_report(analysis, folder)
            job.folder = folder
            job.state, job.stage = "done", "done"
        except Exception as error:  # shown on the page; the server goes on
            job.state, job.error = "failed", f"{type(error).__name__}: {error}"

    def shutdown(self) -> None:
        for job in list(self.jobs.values()):
            self.forget(job)
