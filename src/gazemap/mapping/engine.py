"""``map_recording``: register every frame to the references and map every gaze sample.

A frame passes through :mod:`~gazemap.mapping.jobs` (its chunk registered to every
reference, or read from the cache), then each gaze sample is placed on the references by
the frames around its own time (:mod:`~gazemap.mapping.timeline`), and the outputs are
assembled by :mod:`~gazemap.mapping.assemble` (statuses, AOIs, occlusion, the run record):
a :class:`~gazemap.mapping.result.MappingResult`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from ..errors import ConfigError
from ..recording import Recording, check_clock
from ..references import Reference, load_reference
from .aoi import AOI, whole_image_aoi
from .assemble import assemble, complete
from .config import MapConfig
from .jobs import Job, Progress
from .result import MappingResult

__all__ = ["map_recording", "register_chunks", "chunk_numbers"]


def map_recording(
    recording: Recording,
    references: Sequence[Reference | str | Path],
    aois: list[AOI] | None = None,
    *,
    config: MapConfig = MapConfig(),
    frames: tuple[int, int] | None = None,
    cache_dir: Path | None = None,
    progress: Progress | None = None,
    cancel: Callable[[], bool] | None = None,
) -> MappingResult:
    """Map every gaze sample of ``recording`` onto ``references`` (loaded references, or
    paths of reference images) and their AOIs.

    ``frames`` = (first, stop) restricts the job to a section (stop exclusive); samples
    outside it get status ``outside_video``.  ``cancel`` is polled once per frame; when
    it returns True a :class:`~gazemap.errors.CancelledError` is raised.
    """
    if not references:
        raise ConfigError("at least one reference is needed")
    check_clock(recording)
    config = replace(config, tracker=config.tracker.settled(keyframe=False))
    loaded = [r if isinstance(r, Reference) else load_reference(r) for r in references]
    names = [r.name for r in loaded]
    if len(set(names)) != len(names):
        raise ConfigError(f"reference names must differ: {', '.join(names)}")
    aois = list(aois) if aois else [whole_image_aoi(r.name, *r.size) for r in loaded]
    f0, f1 = frames if frames is not None else (0, recording.frame_count)
    if not 0 <= f0 < f1 <= recording.frame_count:
        raise ConfigError(f"section {f0}..{f1 - 1} is outside the video (0..{recording.frame_count - 1})")
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    p = recording.camera.undistorted_camera_matrix(config.balance)
    job = Job(recording, loaded, p, config, cache_dir, progress, cancel)
    done = job.run(f0, f1)
    timings["reference_features_s"] = job.prepare_s  # before the threads, where any are computed
    stage = time.perf_counter() - t_start - job.prepare_s
    share = min(1.0, job.decode_s / job.busy_s) if job.busy_s > 0 else 0.0
    timings["decode_s"] = stage * share  # the stage's wall time, split as the threads spent it
    timings["registration_s"] = stage - timings["decode_s"]
    t = time.perf_counter()
    result = assemble(recording, loaded, aois, config, (f0, f1), job.gaze_und, done.homographies,
                      done.status, done.inliers, done.occlusion)
    timings["mapping_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    complete(result, recording, method="anchor", section=(f0, f1), timings=timings, config=config, p=p,
             chunks_from_cache=done.chunks_from_cache, reference_chunks_from_cache=done.pairs_from_cache,
             workers=job.workers)
    return result


def chunk_numbers(frame_count: int, config: MapConfig, frames: tuple[int, int] | None = None) -> range:
    """The numbers of the work chunks that frames ``frames`` (first, stop) lie in."""
    f0, f1 = frames if frames is not None else (0, frame_count)
    size = config.tracker.chunk_size(frame_count)
    return range(f0 // size, (f1 - 1) // size + 1)


def register_chunks(recording: Recording, references: Sequence[Reference | str | Path],
                    chunks: Sequence[int], *, config: MapConfig = MapConfig(), cache_dir: Path,
                    progress: Progress | None = None,
                    cancel: Callable[[], bool] | None = None) -> int:
    """Register the frames of the work chunks ``chunks`` (:func:`chunk_numbers`) to
    ``references`` and keep the results in the cache at ``cache_dir``, where they are not
    there already; :func:`map_recording` with the same cache and settings then reads them
    instead of computing them.  Each chunk starts with a fresh search, so chunks can be
    computed apart (on a cluster) and give what one job would.  Returns the number of
    chunk-reference pairs computed."""
    check_clock(recording)
    config = replace(config, tracker=config.tracker.settled(keyframe=False))
    loaded = [r if isinstance(r, Reference) else load_reference(r) for r in references]
    p = recording.camera.undistorted_camera_matrix(config.balance)
    job = Job(recording, loaded, p, config, Path(cache_dir), progress, cancel)
    return job.precompute(chunks)
