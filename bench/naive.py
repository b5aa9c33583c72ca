"""The naive peer the mapping issue measures us against: SIFT on every frame matched to
each reference, RANSAC, and each gaze sample mapped with the frames around it (the same
gaze mapping as gazemap's, so only the registration differs).  No occlusion check."""

from __future__ import annotations

import time
from typing import Any

import cv2
import numpy as np

from gazemap.mapping.aoi import whole_image_aoi
from gazemap.mapping.assemble import assemble, complete
from gazemap.mapping.config import MapConfig
from gazemap.mapping.result import MappingResult
from gazemap.recording import Recording
from gazemap.references import Reference
from gazemap.video import VideoReader


def _sift(gray: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    kps, desc = cv2.SIFT.create(nfeatures=n).detectAndCompute(gray, None)
    return np.array([k.pt for k in kps], np.float64).reshape(-1, 2), desc


def naive_map(rec: Recording, refs: list[Reference], max_frames: int | None = None) -> MappingResult:
    t_start = time.perf_counter()
    p = rec.camera.undistorted_camera_matrix(1.0)
    ref_feats = [_sift(r.gray, 4000) for r in refs]
    matcher = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 48})
    n = rec.frame_count if max_frames is None else min(max_frames, rec.frame_count)
    hs = {r.name: np.full((n, 3, 3), np.nan) for r in refs}
    status = {r.name: np.zeros(n, np.int8) for r in refs}
    inliers = {r.name: np.zeros(n, np.int32) for r in refs}
    with VideoReader(rec.video_path) as reader:
        for i, gray in reader.frames(0, n):
            pts, desc = _sift(np.ascontiguousarray(gray), 1500)
            if desc is None or len(pts) < 8:
                continue
            und = rec.camera.undistorted_from_raw(pts, p)
            for r, (rp, rd) in zip(refs, ref_feats, strict=True):
                _register(matcher, und, desc, rp, rd, i, hs[r.name], status[r.name], inliers[r.name])
    return mapped_from_frames(rec, refs, p, hs, status, inliers, "naive-sift", t_start)


def mapped_from_frames(rec: Recording, refs: list[Reference], p: np.ndarray, hs: dict[str, np.ndarray],
                       status: dict[str, np.ndarray], inliers: dict[str, np.ndarray], method: str,
                       t_start: float) -> MappingResult:
    """The result of per-frame homographies ``hs`` (F, 3, 3 per reference; undistorted
    view ``p``) of the first F frames: each gaze sample mapped by gazemap's own mapping
    through the frames around it, onto whole-image AOIs, with no occlusion check."""
    n = len(next(iter(hs.values())))
    occl = {r.name: np.full(len(rec.gaze), np.nan) for r in refs}
    aois = [whole_image_aoi(r.name, *r.size) for r in refs]
    und = rec.camera.undistorted_from_raw(rec.gaze.xy, p)
    config = MapConfig()
    result = assemble(rec, refs, aois, config, (0, n), und, hs, status, inliers, occl)
    total = time.perf_counter() - t_start
    complete(result, rec, method=method, section=(0, n), timings={"total_s": total}, config=config, p=p)
    return result


def _register(matcher: Any, und: np.ndarray, desc: np.ndarray, rp: np.ndarray, rd: np.ndarray,
              i: int, hs: np.ndarray, status: np.ndarray, inliers: np.ndarray) -> None:
    knn = matcher.knnMatch(desc, rd, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.8 * m[1].distance]
    if len(good) < 10:
        return
    src = und[[m.queryIdx for m in good]]
    dst = rp[[m.trainIdx for m in good]]
    ok = np.isfinite(src).all(axis=1)
    if ok.sum() < 10:
        return
    h, mask = cv2.findHomography(src[ok], dst[ok], cv2.RANSAC, 3.0)
    if h is None or mask.sum() < 10:
        return
    hs[i], status[i], inliers[i] = h / h[2, 2], 1, int(mask.sum())
