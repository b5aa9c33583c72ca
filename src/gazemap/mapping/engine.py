"""``map_recording``: register every frame to the references and map every gaze sample.

A frame passes through :mod:`~gazemap.mapping.jobs` (its chunk registered to every
reference, or read from the cache), then each gaze sample is placed on the references by
the frames around its own time (:mod:`~gazemap.mapping.timeline`), and the outputs are
assembled here (statuses, AOIs, occlusion): a :class:`~gazemap.mapping.result.MappingResult`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import __version__
from .._imaging import in_mask, inside
from ..errors import ConfigError
from ..recording import Recording, check_clock
from ..references import Reference, load_reference
from ..tracking.anchor import LOST, REGISTERED, prepare_reference
from ..video import bracket
from .aoi import AOI, assign, whole_image_aoi
from .clock import CLOCK_NOTE
from .config import MapConfig, keyed_settings
from .jobs import Job, Progress, cache_keys, recording_digest, reference_digest
from .occlusion import changing_content, firm_samples
from .result import STATUSES, TRACK_STATUS, MappingResult
from .timeline import located_positions

__all__ = ["MapConfig", "MappingResult", "map_recording", "register_chunks", "chunk_numbers",
           "cache_keys", "recording_digest", "reference_digest", "keyed_settings", "STATUSES",
           "TRACK_STATUS"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it


# ---------------------------------------------------------------------------- main entry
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
    prepared = [prepare_reference(r, config.tracker) for r in loaded]
    timings["reference_features_s"] = time.perf_counter() - t_start
    t = time.perf_counter()
    job = Job(recording, prepared, p, config, cache_dir, progress, cancel)
    hs, status, inliers, occl, cached = job.run(f0, f1)
    stage = time.perf_counter() - t
    share = min(1.0, job.decode_s / job.busy_s) if job.busy_s > 0 else 0.0
    timings["decode_s"] = stage * share  # the stage's wall time, split as the threads spent it
    timings["registration_s"] = stage - timings["decode_s"]
    t = time.perf_counter()
    result = assemble(recording, loaded, aois, config, (f0, f1), job.gaze_und, hs, status,
                       inliers, occl)
    timings["mapping_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    n_frames = f1 - f0
    result.run.update({
        "gazemap_version": __version__, "opencv_version": cv2.__version__, "method": "anchor",
        "frames": [f0, f1 - 1], "frames_processed": n_frames, "chunks_from_cache": cached[0],
        "reference_chunks_from_cache": cached[1], "workers": job.workers,
        "frames_per_second": n_frames / max(timings["total_s"], 1e-9), "timings": timings,
        "config": config.to_dict(), "references": names,
        "undistorted_camera_matrix": p.tolist(),
    })
    finish(result, recording)
    return result


def chunk_numbers(frame_count: int, config: MapConfig, frames: tuple[int, int] | None = None) -> range:
    """The numbers of the work chunks that frames ``frames`` (first, stop) lie in."""
    f0, f1 = frames if frames is not None else (0, frame_count)
    size = config.tracker.chunk_frames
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
    loaded = [r if isinstance(r, Reference) else load_reference(r) for r in references]
    prepared = [prepare_reference(r, config.tracker) for r in loaded]
    p = recording.camera.undistorted_camera_matrix(config.balance)
    job = Job(recording, prepared, p, config, Path(cache_dir), progress, cancel)
    return job.precompute(chunks)


def finish(result: MappingResult, rec: Recording) -> None:
    """Add what analyses and videos need later: the recording, its camera and clock, and
    the input gaze in raw scene pixels."""
    result.run.update({
        "camera": rec.camera.to_dict(), "first_frame_time": float(rec.frame_times[0]),
        "frame_rate": rec.frame_rate,
        "recording": str(Path(rec.metadata.get("root", rec.video_path.parent)).resolve()),
        "recording_format": rec.metadata.get("format", "unknown"),
        "generic": rec.metadata.get("generic"),  # the gaze table route's options, to read it again
        "time": {"convention": CLOCK_NOTE, "clock": rec.metadata.get("clock", "one clock for gaze and video"),
                 "first_frame_timestamp": float(rec.frame_times[0])},
    })
    g = rec.gaze
    result.scene_gaze = pd.DataFrame({"timestamp": g.timestamps, "x": g.xy[:, 0], "y": g.xy[:, 1],
                                      "confidence": g.confidence})


def assemble(rec: Recording, references: list[Reference], aois: list[AOI], config: MapConfig,
              section: tuple[int, int], und: Array, hs: dict[str, Array],
              status: dict[str, NDArray[np.int8]], inliers: dict[str, NDArray[np.int32]],
              occl: dict[str, Array]) -> MappingResult:
    """The mapping's outputs from the per-frame results of a section (``hs``: each
    reference's homographies, undistorted scene -> reference pixels, with ``status`` and
    ``inliers`` per frame; ``occl``: each sample's occlusion score) and the gaze
    undistorted (``und``): each sample's reference, place, AOI and status.  Every method
    ends here (the chain method and the naive peer too)."""
    f0, f1 = section
    g = rec.gaze
    n = len(g)
    t = g.timestamps
    half = rec.frame_interval / 2
    in_section = (t >= rec.frame_times[f0] - half) & (t <= rec.frame_times[f1 - 1] + half)
    i0, i1, w = bracket(rec.frame_times, t)
    near = np.where(w > 0.5, i1, i0)
    per_ref, pos, on = {}, {}, {}
    for r in references:
        xy = located_positions(hs[r.name], f0, i0, i1, w, und, in_section, rec.frame_times, r.size,
                                config.cubic_reach, r.region)
        pos[r.name] = xy
        on[r.name] = inside(xy, r.size) & in_mask(r.mask, xy)
        per_ref[r.name] = pd.DataFrame({"timestamp": t, "frame": near,
                                        "visible": np.isfinite(xy).all(axis=1).astype(int),
                                        "x": xy[:, 0], "y": xy[:, 1]})
    chosen = np.full(n, -1)
    best = np.full(n, -1.0)
    k_near = np.clip(near - f0, 0, f1 - f0 - 1)
    for j, r in enumerate(references):
        score = np.where(on[r.name], inliers[r.name][k_near].astype(float), -1.0)
        better = on[r.name] & (score > best)
        chosen[better], best[better] = j, score[better]
    ref_name = np.array([r.name for r in references] + [""], dtype=object)[chosen]
    ref_xy = np.full((n, 2), np.nan)
    occluded = np.zeros(n, bool)
    for j, r in enumerate(references):
        m = chosen == j
        ref_xy[m] = pos[r.name][m]
        s = occl[r.name][m]
        occluded[m] = np.isfinite(s) & (s < config.occlusion.threshold)
    firm = firm_samples([r.name for r in references], chosen, inliers, status, k_near, LOST)
    hints = changing_content(aois, ref_name, ref_xy, occluded & (chosen >= 0), firm,
                             config.changing_share, config.changing_occluded) \
        if config.occlusion_check == "auto" else []
    occluded &= config.occlusion_check == "auto"
    for a in (a for a in aois if a.dynamic):
        occluded &= ~((ref_name == a.reference) & AOI.inside(a.coords(ref_xy)))
    low = g.confidence < config.low_confidence
    st = np.full(n, "not_visible", dtype=object)
    st[np.any([status[r.name][k_near] != LOST for r in references], axis=0)] = "off_reference"
    st[chosen >= 0] = "mapped"
    st[(chosen >= 0) & occluded] = "occluded"
    st[low] = "low_confidence"
    st[~in_section] = "outside_video"
    aoi_name, aoi_uv = assign(aois, ref_name, ref_xy, st == "mapped")
    gaze = pd.DataFrame({
        "timestamp": t, "frame": np.where(in_section, near, -1), "status": st,
        "aoi": aoi_name, "aoi_x": aoi_uv[:, 0], "aoi_y": aoi_uv[:, 1],
        "reference": np.where(st == "outside_video", "", ref_name),
        "ref_x": np.where(st == "outside_video", np.nan, ref_xy[:, 0]),
        "ref_y": np.where(st == "outside_video", np.nan, ref_xy[:, 1]),
        "confidence": g.confidence,
    })
    homs = {r.name: _homography_table(rec, f0, hs[r.name], status[r.name], inliers[r.name])
            for r in references}
    counts = {s: int((st == s).sum()) for s in STATUSES}
    located = {r.name: float(np.mean(status[r.name] != LOST)) for r in references}
    run = {"status_counts": counts, "share_of_frames_located": located,
           "registrations": {r.name: int((status[r.name] == REGISTERED).sum()) for r in references},
           "hints": hints}
    return MappingResult(gaze, per_ref, homs, references, aois, run)


def _homography_table(rec: Recording, f0: int, hs: Array, status: NDArray[np.int8],
                      inliers: NDArray[np.int32]) -> pd.DataFrame:
    frames = np.arange(f0, f0 + len(hs))
    df = pd.DataFrame({"frame": frames, "timestamp": rec.frame_times[frames],
                       "status": [TRACK_STATUS[int(s)] for s in status], "inliers": inliers})
    flat = hs.reshape(-1, 9)
    for k in range(9):
        df[f"h{k // 3}{k % 3}"] = flat[:, k]
    return df
