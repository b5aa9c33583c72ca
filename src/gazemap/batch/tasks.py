"""The study's task functions, run on Dask workers (or in the calling process).

Each takes its task's ``spec`` (plain data: paths and settings), reads its inputs by
path (a filesystem every worker sees), writes its outputs under temporary names that are
renamed when complete, and writes its manifest last (:func:`finish`), so that a task cut
off anywhere leaves nothing a later run mistakes for done.  Timings go to the manifest,
not the outputs: a run resumed after a crash writes the same bytes as one that was not.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from .._io import atomic_file
from ..mapping.aoi import load_aois, reference_aois
from ..references import load_reference
from .outputs import study_outputs
from .plan import BOOKS, Task, manifest_path, map_config, open_route

__all__ = ["run_task", "cache_dir", "VOLATILE"]

VOLATILE = ("timings", "frames_per_second", "workers", "chunks_from_cache", "reference_chunks_from_cache")
"""``run.json`` entries that differ from run to run; a batch keeps them in the manifest."""


def cache_dir(out: str | Path) -> Path:
    """The study's registration cache: shared by its workers, one folder per version."""
    from .. import __version__

    return Path(out) / BOOKS / "cache" / __version__


def run_task(task: Task, *_after: Any) -> dict[str, Any]:
    """Run ``task`` (``_after``: the results of the tasks it waits for, unused) and return
    its manifest."""
    import cv2

    cv2.setNumThreads(1)  # a worker is one thread; OpenCV ignores the usual variables
    t = time.perf_counter()
    outputs, stats = _KINDS[task.kind](task.spec)
    stats["seconds"] = time.perf_counter() - t
    return finish(task, outputs, stats)


def finish(task: Task, outputs: list[str], stats: dict[str, Any]) -> dict[str, Any]:
    """Write ``task``'s manifest (outputs relative to the study's output folder)."""
    out = Path(task.spec["out"])
    done = {"id": task.id, "key": task.key, "parts": task.parts, "outputs": sorted(outputs),
            "stats": stats, "recording": task.recording}
    path = manifest_path(out, task.id)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(done, indent=1, default=str) + "\n")
    return done


def _config(spec: dict[str, Any]):
    return map_config(spec["tracker"], spec["occlusion"])


def _register(spec: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    from ..mapping.cache import ChunkCache
    from ..mapping.engine import register_chunks
    from ..mapping.jobs import cache_keys

    rec = open_route(spec["route"])
    refs = [load_reference(p) for p in spec["references"]]
    config, root = _config(spec), cache_dir(spec["out"])
    computed = register_chunks(rec, refs, spec["chunks"], config=config, cache_dir=root)
    out = Path(spec["out"])
    outputs = []
    for key in cache_keys(rec, refs, config).values():
        folder = ChunkCache(root, key).folder
        assert folder is not None
        outputs += [(folder / f"chunk_{c:06d}.npz").relative_to(out).as_posix() for c in spec["chunks"]]
    return outputs, {"computed": computed}


def _inputs(rec, spec: dict[str, Any]) -> list[Path]:
    named = [rec.video_path, *spec["references"], spec.get("aois") or None]
    return [Path(p) for p in named if p]


def _map(spec: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    from ..mapping import map_recording, write_result

    rec = open_route(spec["route"])
    f0, f1 = spec["section"]
    if spec.get("keyframe") is not None:
        result = _map_keyframe(rec, spec)
    else:
        refs = [load_reference(p) for p in spec["references"]]
        aois = reference_aois(spec["aois"], [r.name for r in refs]) if spec.get("aois") else None
        result = map_recording(rec, refs, aois, config=_config(spec), frames=(f0, f1),
                               cache_dir=cache_dir(spec["out"]))
    stats = {k: result.run.pop(k) for k in VOLATILE if k in result.run}
    folder = Path(spec["out"]) / spec["name"]
    write_result(result, folder, protect=_inputs(rec, spec))
    return _listed(folder, spec["out"], "map"), stats


def _map_keyframe(rec, spec: dict[str, Any]):
    """Map onto the keyframe ``spec["keyframe"]``, by the anchor or the chain method."""
    from ..mapping import map_keyframe
    from ..mapping.chain import map_chain

    frame = spec["keyframe"]
    raw = load_aois(spec["aois"], [f"keyframe_{frame}"]) if spec.get("aois") else None
    mapper = map_chain if spec["method"] == "chain" else map_keyframe
    return mapper(rec, frame, raw, config=_config(spec), frames=tuple(spec["section"]),
                  cache_dir=cache_dir(spec["out"]))


def _listed(folder: Path, out: str | Path, command: str | None = None) -> list[str]:
    """The files the manifest of ``folder`` lists (as ``command``'s, or any), relative to ``out``."""
    from ..ownership import MANIFEST

    files = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))["files"]
    rel = folder.relative_to(Path(out)).as_posix()
    return [f"{rel}/{f}" for f, cmd in files.items() if command is None or cmd == command]


def _analyze(spec: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    from ..analysis import AnalysisConfig, FixationConfig, analyze, write_analysis
    from ..export import result_tables, write_eyetrace, write_tables
    from ..mapping import read_result
    from ..viz import write_heatmaps, write_report

    folder = Path(spec["out"]) / spec["name"]
    result = read_result(folder)
    analysis = analyze(result, AnalysisConfig(fixations=FixationConfig(method=spec["fixations"])))
    written = write_analysis(analysis, folder, result.run.get("first_frame_time"))
    written += write_heatmaps(result, analysis, folder)
    if spec["report"]:
        written.append(write_report(result, analysis, folder / "report.html"))
    for fmt in spec["exports"]:
        if fmt == "eyetrace":
            written += write_eyetrace(result, folder / "export" / fmt)
        else:
            extra = {"fixations": analysis.fixations, "aoi_metrics": analysis.aoi_metrics}
            written += write_tables(result_tables(result, extra), folder / "export" / fmt, fmt)
    out = Path(spec["out"])
    return sorted(Path(p).relative_to(out).as_posix() for p in written), {
        "fixations": len(analysis.fixations)}


def _study(spec: dict[str, Any]) -> tuple[list[str], dict[str, Any]]:
    out = Path(spec["out"])
    written = study_outputs(out, spec["recordings"], spec["failures"], spec["minutes"], spec["report"])
    return sorted(p.relative_to(out).as_posix() for p in written), {}


_KINDS = {"register": _register, "map": _map, "analyze": _analyze, "study": _study}

