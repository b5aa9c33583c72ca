"""The outputs of a mapping, built in one place for every method (the default, the
chain method and the benchmarks' naive peer): each gaze sample's reference, place, AOI
and status from the per-frame homographies (:func:`assemble`), and the run record that
``run.json`` holds (:func:`complete`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .. import __version__
from .._imaging import in_mask, inside
from ..recording import Recording
from ..references import Reference
from ..tracking.state import LOST, REGISTERED
from ..video import bracket
from .aoi import AOI, assign
from .clock import CLOCK_NOTE
from .config import MapConfig
from .occlusion import changing_content, firm_samples
from .result import STATUSES, TRACK_STATUS, MappingResult
from .timeline import located_positions

__all__ = ["assemble", "complete"]

Array = NDArray[np.floating]


def complete(result: MappingResult, rec: Recording, *, method: str, section: tuple[int, int],
             timings: dict[str, float], config: MapConfig, p: Array, **extra: Any) -> None:
    """Fill the run record every method writes to ``run.json``: the versions, the method
    and its section, speed and timings, settings, references and the undistorted view
    ``p``; then ``extra`` (what the method adds); then what analyses and videos need later
    (the recording, its camera and clock) and the input gaze in raw scene pixels."""
    f0, f1 = section
    result.run.update({
        "gazemap_version": __version__, "opencv_version": cv2.__version__, "method": method,
        "frames": [f0, f1 - 1], "frames_processed": f1 - f0,
        "frames_per_second": (f1 - f0) / max(timings.get("total_s", 0.0), 1e-9), "timings": timings,
        "config": config.to_dict(), "references": [r.name for r in result.references],
        "undistorted_camera_matrix": np.asarray(p).tolist(), **extra,
    })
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
    firm = firm_samples([r.name for r in references], chosen, inliers, status, k_near, LOST,
                        config.changing_firm)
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
