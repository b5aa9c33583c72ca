"""Mapping jobs run in the background for the page: progress, cancel, outcome.

A job maps one recording of the project onto its references (or its keyframe) with its
AOIs, writes the mapping folder, analyzes it (fixations, AOI metrics, heatmaps) and
writes its report, as ``gazemap map`` then ``analyze`` and ``report`` would.  The cache
is the command line's, so a second run with other AOIs reads every registration from it
and the job says so.
"""

from __future__ import annotations

import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import CancelledError, GazemapError

__all__ = ["Job", "Jobs"]


@dataclass
class Job:
    """A mapping run in the background for the page: its state, progress, message and a cancel
    flag."""
    id: str
    recording: str
    state: str = "running"
    """running, done, failed or cancelled."""
    done: int = 0
    total: int = 0
    started: float = field(default_factory=time.perf_counter)
    message: str = ""
    cancel: threading.Event = field(default_factory=threading.Event)

    def view(self) -> dict[str, Any]:
        """The job as the page shows it: state, frames done, frames per second and seconds
        left."""
        elapsed = max(time.perf_counter() - self.started, 1e-9)
        rate = self.done / elapsed
        left = (self.total - self.done) / rate if rate > 0 and self.total else None
        return {"id": self.id, "recording": self.recording, "state": self.state, "done": self.done,
                "total": self.total, "frames_per_second": round(rate, 1),
                "seconds_left": None if left is None else round(left, 1), "message": self.message}


class Jobs:
    """The workbench's background jobs, at most one running per recording."""
    def __init__(self) -> None:
        self.jobs: dict[str, Job] = {}
        self.lock = threading.Lock()

    def start(self, recording: str, work: Any) -> Job:
        """Run ``work(job)`` in a thread; at most one job per recording at a time."""
        with self.lock:
            if any(j.recording == recording and j.state == "running" for j in self.jobs.values()):
                raise GazemapError("this recording is being mapped already")
            job = Job(uuid.uuid4().hex[:12], recording)
            self.jobs[job.id] = job
        threading.Thread(target=self._run, args=(job, work), daemon=True, name=f"job-{job.id}").start()
        return job

    def _run(self, job: Job, work: Any) -> None:
        try:
            job.message = work(job)
            job.state = "done"
        except CancelledError:
            job.state, job.message = "cancelled", "cancelled: nothing was written"
        except GazemapError as exc:
            job.state, job.message = "failed", str(exc)
        except Exception as exc:  # noqa: BLE001 - said on the page in one line
            job.state, job.message = "failed", f"{type(exc).__name__}: {exc}"

    def get(self, jid: str) -> Job:
        """The job with id ``jid`` (KeyError where there is none)."""
        return self.jobs[jid]


def progress_of(job: Job):
    """A ``progress(done, total)`` callback that fills ``job``."""
    def progress(done: int, total: int) -> None:
        job.done, job.total = done, total
    return progress


def output_summary(folder: Path, run: dict[str, Any]) -> str:
    """One line on what a finished job wrote and what came from the cache."""
    counts = run.get("status_counts", {})
    total = max(1, sum(counts.values()))
    cached = run.get("reference_chunks_from_cache")
    note = f"; {cached} registration chunk(s) from the cache" if cached else ""
    return f"mapped {counts.get('mapped', 0) / total:.1%} of samples into {folder.name}{note}"
