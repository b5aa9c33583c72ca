"""Run a study's tasks on Dask distributed: a local cluster of processes, or an existing
scheduler by its address, by the same code.

The driver plans (:func:`~gazemap.batch.plan.plan_study`), submits every task that must
run with the tasks it waits for, and follows them as they finish: a failed task fails
its recording (its later tasks are not run) and not the study; the study's own task
runs last over the recordings that were mapped.  Workers run one task at a time (one
thread each), with OpenCV's threads set to one inside each worker.  Tasks read and
write files by path: on a cluster, the study's files and its output folder must lie on
a filesystem every worker sees.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from distributed import WorkerPlugin

from .._io import atomic_file
from ..errors import GazemapError
from ..ownership import check_folder, owned_file
from .plan import BOOKS, Planned, Task, plan_study, study_task_of, why
from .study import Study
from .tasks import run_task

__all__ = ["run_study", "StudyRun", "dry_run_lines"]

_PARTIAL = re.compile(r"^\..+\.part(\.[A-Za-z0-9]+)?$")


@dataclass
class StudyRun:
    """What a study's run did: the tasks run, those skipped as done before, the failures (task
    -> the error's line), the frames registered and the time it took."""
    planned: Planned
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failures: dict[str, str] = field(default_factory=dict)
    frames: int = 0
    seconds: float = 0.0


def dry_run_lines(planned: Planned) -> list[str]:
    """What a run would do: one line per task (run and why, or done), and the failures."""
    lines = [f"{'run ' if t.reason else 'done'}  {t.id}" + (f"  ({t.reason})" if t.reason else "")
             for t in planned.tasks]
    lines += [f"fail  {name}: {error}" for name, error in planned.failures.items()]
    todo = sum(bool(t.reason) for t in planned.tasks)
    lines.append(f"{todo} of {len(planned.tasks)} tasks would run, {len(planned.tasks) - todo} are done")
    return lines


class _WorkerSetup(WorkerPlugin):
    """A Dask worker plugin: OpenCV's own threads set inside each worker process, and
    the C heap left to keep what it frees (:func:`_keep_heap`)."""

    name = "gazemap-worker-setup"

    def __init__(self, n: int = 1):
        self.n = n

    def setup(self, worker: Any) -> None:
        import cv2

        cv2.setNumThreads(self.n)
        _keep_heap()


def _keep_heap() -> None:
    """Undo, in a worker, the 64 KiB trim threshold Dask's nanny starts workers with
    (``MALLOC_TRIM_THRESHOLD_``): glibc then gives freed memory back at once and takes it
    again for the next frame, which slowed a chunk's registration by a third.  Large
    blocks are kept on the heap (as glibc's own adaptive thresholds come to do).  Linux
    with glibc only; elsewhere nothing is done."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt(-1, 256 * 2**20)  # M_TRIM_THRESHOLD
        libc.mallopt(-3, 32 * 2**20)  # M_MMAP_THRESHOLD (glibc's largest)
    except (OSError, AttributeError):
        pass


class _Progress:
    """One line on a stream: tasks done, frames registered per second, time left."""

    def __init__(self, tasks: list[Task], stream: TextIO):
        self.total, self.frames = len(tasks), sum(t.frames for t in tasks)
        self.done = self.frames_done = 0
        self.stream, self.start = stream, time.perf_counter()

    def __call__(self, task: Task) -> None:
        self.done += 1
        self.frames_done += task.frames
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        rate = self.frames_done / elapsed
        left = (self.frames - self.frames_done) / rate if rate > 0 else float("nan")
        eta = f"{left:.0f} s left" if left == left else "? s left"
        self.stream.write(f"\rstudy: {self.done}/{self.total} tasks, {self.frames_done}/{self.frames} "
                          f"frames, {rate:.1f} frames/s, {eta} ")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _clean_partials(out: Path) -> None:
    """Remove what tasks cut off (a crash, a killed worker) left under temporary names."""
    for folder in [out, out / BOOKS, *[p for p in out.iterdir() if p.is_dir()]]:
        for path in folder.rglob(".*.part*") if folder != out else folder.glob(".*.part*"):
            if _PARTIAL.match(path.name):
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)


def _start(out: Path, study: Study, force: bool) -> None:
    """Claim ``out`` for the study (refused where it holds files gazemap did not write)
    and write down what the study is (``batch.json``)."""
    import json

    check_folder(out, "batch", force)
    out.mkdir(parents=True, exist_ok=True)
    _clean_partials(out)
    plan = {"study": str(study.path), "recordings": [
        {"name": p.name, "route": p.route, "references": list(p.references), "aois": p.aois,
         "occlusion": p.occlusion, "fixations": p.fixations, "start": p.start, "end": p.end}
        for p in study.recordings], "tracker": study.tracker, "exports": list(study.exports),
        "report": study.report, "task_frames": study.task_frames}
    with owned_file(out / "batch.json", "batch") as tmp:
        tmp.write_text(json.dumps(plan, indent=2) + "\n")


def _client(workers: int, scheduler: str | None):
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise GazemapError(f"cannot reach the Dask scheduler at {scheduler} ({exc})") from None
        return client, None
    n = workers or max(1, min(os.cpu_count() or 1, 8))
    # a task's error is the recording's failure, said once in the summary: not logged by
    # the workers with its traceback
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def run_study(study: Study, out: Path, *, workers: int = 0, scheduler: str | None = None,
              force: bool = False, stream: TextIO | None = None) -> StudyRun:
    """Run every task of ``study`` that is not done yet; failures are collected, not raised."""
    out = Path(out).resolve()
    stream = stream if stream is not None else sys.stderr
    _start(out, study, force)
    planned = plan_study(study, out)
    run = StudyRun(planned, failures=dict(planned.failures))
    todo = [t for t in planned.tasks if t.reason and t.kind != "study"]
    run.skipped = [t.id for t in planned.tasks if not t.reason]
    t0 = time.perf_counter()
    progress = _Progress(todo + [planned.tasks[-1]], stream)
    if todo:
        client, cluster = _client(workers, scheduler)
        try:
            client.register_plugin(_WorkerSetup(1))
            _follow(client, todo, run, progress)
            study_task = study_task_of(study, out, [t for t in planned.tasks if t.kind != "study"
                                                     and t.recording not in run.failures],
                                       run.failures, planned.minutes)
            study_task.reason = why(out, study_task)
            if study_task.reason:
                _follow(client, [study_task], run, progress)
            else:
                progress(study_task)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        study_task = planned.tasks[-1]
        if study_task.reason:
            try:
                run_task(study_task)
                run.ran.append(study_task.id)
            except Exception as exc:  # noqa: BLE001 - said in the summary, as on a worker
                run.failures["study"] = _one_line(exc)
        progress(study_task)
    run.seconds = time.perf_counter() - t0
    _log(out, run)
    return run


def _follow(client: Any, tasks: list[Task], run: StudyRun, done: Callable[[Task], None]) -> None:
    """Submit ``tasks`` (each after the ones it waits for among them) and wait for all."""
    from distributed import as_completed

    futures: dict[str, Any] = {}
    by_key: dict[str, Task] = {}
    for task in tasks:
        after = [futures[a] for a in task.after if a in futures]
        key = f"gazemap-{task.id}-{task.key[:12]}"
        futures[task.id] = client.submit(run_task, task, *after, key=key, pure=False, retries=0)
        by_key[key] = task
    for future in as_completed(list(futures.values())):
        task = by_key[future.key]
        try:
            stats = future.result()["stats"]
        except Exception as exc:  # noqa: BLE001 - the recording fails, the study goes on
            if task.recording not in run.failures:
                run.failures[task.recording or "study"] = _one_line(exc)
            done(task)
            continue
        run.ran.append(task.id)
        if task.kind != "register" or stats.get("computed"):  # not all from the cache
            run.frames += task.frames
        done(task)


def _one_line(exc: BaseException) -> str:
    text = str(exc) if isinstance(exc, GazemapError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split())


def _log(out: Path, run: StudyRun) -> None:
    """The run's timings and counts, in the bookkeeping folder (not an output)."""
    import json

    entry = {"ran": run.ran, "skipped": len(run.skipped), "failures": run.failures,
             "frames_registered": run.frames, "seconds": run.seconds,
             "frames_per_second": run.frames / run.seconds if run.seconds > 0 else 0.0}
    with atomic_file(out / BOOKS / "last_run.json") as tmp:
        tmp.write_text(json.dumps(entry, indent=1) + "\n")
