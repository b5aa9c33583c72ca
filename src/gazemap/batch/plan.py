"""A study as tasks, each keyed by what it reads, and which of them must run.

Per recording: one ``register`` task per run of work chunks (every reference's
registrations in those frames, kept in the study's cache), then ``map`` (gaze onto the references and
AOIs, the mapping folder), then ``analyze`` (fixations, AOI metrics, heatmaps, report,
exports); last ``study`` (the tables, heatmaps and report over all recordings).

A task's key is a digest of its parts: for ``register`` the recording (video content,
frame and gaze times, gaze, camera), the references, the settings registration reads,
its chunks and gazemap's version; ``map`` adds the AOIs, the section and the settings
of the assembly; ``analyze`` the analysis settings.  A finished task leaves a manifest
(``OUT/.batch/tasks/<task>.json``: key, parts, outputs) written after its outputs; a
task runs again only where its manifest is missing, its key differs (the manifest's
parts say which part changed) or an output is gone.  Other AOIs so change ``map`` and
what follows, never ``register``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..mapping.cache import digest, fingerprint_file
from ..mapping.config import MapConfig, keyed_settings
from ..mapping.engine import chunk_numbers
from ..mapping.jobs import recording_digest, reference_digest
from ..recording import Recording, section_frames
from ..references import load_reference
from ..tracking.config import TrackerConfig
from .study import RecordingPlan, Study

__all__ = ["Task", "Planned", "plan_study", "map_config", "open_route", "BOOKS",
           "manifest_path", "why"]

BOOKS = ".batch"
"""The study output's bookkeeping folder: task manifests, the registration cache, the log."""


@dataclass
class Task:
    """One unit of a study's work: its kind, the key of what it depends on (its inputs'
    fingerprints and settings), what it computes, and the tasks it must wait for."""
    id: str
    kind: str
    """``register``, ``map``, ``analyze`` or ``study``."""
    key: str
    parts: dict[str, str]
    spec: dict[str, Any]
    after: list[str] = field(default_factory=list)
    recording: str = ""
    frames: int = 0
    """Frames it registers (progress)."""
    reason: str = ""
    """Why it runs ("" where its manifest says it is done)."""


@dataclass
class Planned:
    """A study's plan: the tasks to run, in an order that respects their dependencies, and the
    recordings that could not be planned."""
    tasks: list[Task]
    failures: dict[str, str]
    """Recordings that could not be planned: name -> the error's line."""
    minutes: dict[str, float]
    """Minutes of video mapped per recording."""


def map_config(tracker: dict[str, Any], occlusion: str) -> MapConfig:
    """A study's mapping settings: its tracker settings, a recording's occlusion check,
    one thread (a worker is one)."""
    return MapConfig(tracker=TrackerConfig(**tracker), occlusion_check=occlusion, workers=1)


def open_route(route: dict[str, Any]) -> Recording:
    """The recording a plan's route names."""
    if "generic" in route:
        from ..readers.generic import generic_from_run

        return generic_from_run(route["generic"])
    from ..readers import open_recording

    return open_recording(route["path"], route.get("format") or None)


def manifest_path(out: Path, task_id: str) -> Path:
    """Where the manifest of task ``task_id`` is kept under the study's output folder ``out``."""
    return Path(out) / BOOKS / "tasks" / (task_id.replace("/", "__") + ".json")


def why(out: Path, task: Task) -> str:
    """Why ``task`` must run, or "" where its manifest shows it done with this key."""
    path = manifest_path(out, task.id)
    try:
        done = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "not run before"
    if done.get("key") != task.key:
        old = done.get("parts", {})
        changed = [k for k, v in task.parts.items() if old.get(k) != v]
        return f"{', '.join(changed) or 'its inputs'} changed"
    missing = [f for f in done.get("outputs", []) if not (Path(out) / f).exists()]
    return f"{missing[0]} is gone" if missing else ""


def _recording_tasks(study: Study, plan: RecordingPlan, out: Path) -> tuple[list[Task], float]:
    from ..recording import check_clock

    rec = open_route(plan.route)
    check_clock(rec)
    section = section_frames(rec, plan.start, plan.end)
    config = map_config(study.tracker, plan.occlusion)
    spec = {"name": plan.name, "route": plan.route, "out": str(out), "tracker": study.tracker,
            "occlusion": plan.occlusion, "section": list(section or (0, rec.frame_count))}
    if plan.keyframe is not None:
        return _keyframe_tasks(study, plan, rec, config, spec)
    refs = [load_reference(p) for p in plan.references]
    names = [r.name for r in refs]
    if len(set(names)) != len(names):
        from ..errors import ConfigError

        raise ConfigError(f"reference names must differ: {', '.join(names)}")
    f0, f1 = section or (0, rec.frame_count)
    numbers = list(chunk_numbers(rec.frame_count, config, section))
    size = config.tracker.chunk_size(rec.frame_count)
    per_task = max(1, round(study.task_frames / size))
    common = {"version": __version__, "recording": recording_digest(rec),
              "settings": digest(keyed_settings(config))}
    tasks, reg_keys = [], []
    common["references"] = digest(sorted(reference_digest(r) for r in refs))
    for i in range(0, len(numbers), per_task):
        group = numbers[i:i + per_task]
        parts = {**common, "chunks": f"{group[0]}-{group[-1]}"}
        frames = min(rec.frame_count, (group[-1] + 1) * size) - group[0] * size
        task = Task(f"register/{plan.name}/{group[0]:05d}-{group[-1]:05d}", "register", digest(parts),
                    parts, {**spec, "references": list(plan.references), "chunks": group},
                    recording=plan.name, frames=frames)
        tasks.append(task)
        reg_keys.append(task.key)
    aois = fingerprint_file(Path(plan.aois)) if plan.aois else ""
    map_parts = {"version": __version__, "registration": digest(reg_keys), "aois": aois,
                 "section": f"{f0}-{f1}", "settings": digest(config.to_dict())}
    mapping = Task(f"map/{plan.name}", "map", digest(map_parts), map_parts,
                   {**spec, "references": list(plan.references), "aois": plan.aois},
                   [t.id for t in tasks], plan.name)
    return tasks + [mapping, _analysis(study, plan, mapping, spec)], _minutes(rec, f0, f1)


def _keyframe_tasks(study: Study, plan: RecordingPlan, rec: Recording, config: MapConfig,
                    spec: dict[str, Any]) -> tuple[list[Task], float]:
    """A recording mapped onto a keyframe: one ``map`` task registers and maps (the
    keyframe's planes, or the chain of frames, are one job), then ``analyze``."""
    f0, f1 = spec["section"]
    parts = {"version": __version__, "recording": recording_digest(rec), "method": plan.method,
             "keyframe": str(plan.keyframe), "aois": fingerprint_file(Path(plan.aois)) if plan.aois else "",
             "section": f"{f0}-{f1}", "settings": digest(config.to_dict())}
    mapping = Task(f"map/{plan.name}", "map", digest(parts), parts,
                   {**spec, "references": [], "aois": plan.aois, "keyframe": plan.keyframe,
                    "method": plan.method}, [], plan.name, frames=f1 - f0)
    return [mapping, _analysis(study, plan, mapping, spec)], _minutes(rec, f0, f1)


def _analysis(study: Study, plan: RecordingPlan, mapping: Task, spec: dict[str, Any]) -> Task:
    parts = {"mapping": mapping.key, "analysis": digest(plan.fixations, study.exports, study.report)}
    return Task(f"analyze/{plan.name}", "analyze", digest(parts), parts,
                {**spec, "fixations": plan.fixations, "exports": list(study.exports),
                 "report": study.report}, [mapping.id], plan.name)


def _minutes(rec: Recording, f0: int, f1: int) -> float:
    return float(rec.frame_times[f1 - 1] - rec.frame_times[f0]) / 60 if f1 > f0 else 0.0


def plan_study(study: Study, out: Path) -> Planned:
    """Every task of ``study`` written into ``out``, each with why it runs."""
    from ..errors import GazemapError

    out = Path(out)
    tasks: list[Task] = []
    failures: dict[str, str] = {}
    minutes: dict[str, float] = {}
    for plan in study.recordings:
        path = Path(plan.route.get("path", "")).resolve()
        if "path" in plan.route and (path == out.resolve() or out.resolve() in path.parents):
            continue  # the study's own output, listed by a glob such as "*"
        try:
            found, minutes[plan.name] = _recording_tasks(study, plan, out)
        except GazemapError as exc:
            failures[plan.name] = str(exc)
            continue
        tasks += found
    study_task = study_task_of(study, out, tasks, failures, minutes)
    for task in tasks + [study_task]:
        task.reason = why(out, task)
    return Planned(tasks + [study_task], failures, minutes)


def study_task_of(study: Study, out: Path, tasks: list[Task], failures: dict[str, str],
                  minutes: dict[str, float]) -> Task:
    """The study's task over the recordings whose analysis is among ``tasks``."""
    analyses = {t.recording: t.key for t in tasks if t.kind == "analyze"}
    parts = {"recordings": digest(sorted(analyses.items())), "failures": digest(sorted(failures.items())),
             "report": digest(study.report)}
    spec = {"out": str(out), "recordings": sorted(analyses), "failures": dict(sorted(failures.items())),
            "minutes": {k: minutes[k] for k in sorted(analyses)}, "report": study.report}
    return Task("study", "study", digest(parts), parts, spec, [f"analyze/{n}" for n in sorted(analyses)])
