"""The thesis's tracking visualization (chapter 3.3.4) for a ``--method chain`` mapping.

On each undistorted frame: the central rectangle in cyan; where that rectangle was in
the previous frames, carried into this frame by the tracking, in green; the gaze of
this frame as blue crosses and of the previous frames in magenta, joined while
consecutive and inside the view; everything of earlier frames fades out over
``FADE`` frames.  From the keyframe on, the ROIs (AOIs) are drawn in amber and do not
fade.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..geometry import apply_in_front
from ..mapping.result import MappingResult
from ..ownership import owned_file
from ..recording import Recording
from ..tracking.chain import rect_corners
from ..video import VideoReader, VideoWriter
from .video import homographies_by_frame

__all__ = ["write_chain_video", "FADE", "CYAN", "GREEN", "BLUE", "MAGENTA", "AMBER"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
FADE = 20
CYAN, GREEN, BLUE, MAGENTA, AMBER = (255, 255, 0), (0, 255, 0), (255, 0, 0), (255, 0, 255), (0, 191, 255)


def _cross(img: NDArray[np.uint8], p: Array, colour: tuple[int, int, int], size: int) -> None:
    x, y = int(round(p[0])), int(round(p[1]))
    cv2.line(img, (x - size, y - size), (x + size, y + size), colour, 2, cv2.LINE_AA)
    cv2.line(img, (x - size, y + size), (x + size, y - size), colour, 2, cv2.LINE_AA)


def _gaze_by_frame(result: MappingResult, und: Array) -> dict[int, Array]:
    ok = (result.gaze["confidence"] >= 0.6).to_numpy() & np.isfinite(und).all(axis=1)
    rows = result.gaze[ok].groupby("frame").indices
    idx = np.nonzero(ok)[0]
    return {int(f): und[idx[r]] for f, r in rows.items()}


def _inside(p: Array, w: int, h: int) -> NDArray[np.bool_]:
    return (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)


def _draw_past(img: NDArray[np.uint8], age: int, k_from_j: Array, rect: Array,
               gaze: Array | None, w: int, h: int) -> None:
    poly = apply_in_front(k_from_j, rect)
    if np.isfinite(poly).all():
        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, GREEN, 1, cv2.LINE_AA)
    if gaze is not None and len(gaze):
        pts = apply_in_front(k_from_j, gaze)
        ok = np.isfinite(pts).all(axis=1) & _inside(pts, w, h)
        for a, b, good in zip(pts[:-1], pts[1:], ok[:-1] & ok[1:], strict=True):
            if good:
                cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), MAGENTA, 1,
                         cv2.LINE_AA)
        for p in pts[ok]:
            _cross(img, p, MAGENTA, 4)


def write_chain_video(result: MappingResult, rec: Recording, path: Path,
                      progress: Callable[[int, int], None] | None = None) -> Path:
    """The chain method's tracking video: each undistorted frame with the keyframe's central
    rectangle and ROIs carried into it, and the gaze."""
    if result.run.get("method") != "chain":
        raise ConfigError("the tracking visualization is for mappings made with --method chain")
    name = result.references[0].name
    nums, key_from = homographies_by_frame(result)[name]
    keyframe = int(result.run["keyframe"])
    p = np.asarray(result.run["undistorted_camera_matrix"], np.float64)
    rect = rect_corners(tuple(result.run["central_rectangle"]))
    assert result.scene_gaze is not None
    und = rec.camera.undistorted_from_raw(result.scene_gaze[["x", "y"]].to_numpy(np.float64), p)
    gaze = _gaze_by_frame(result, und)
    maps = rec.camera.undistortion_maps(p)
    w, h = rec.size
    rois = [a.corners for a in result.aois]
    with owned_file(Path(path), "video", ".part.mp4") as tmp, VideoReader(rec.video_path) as reader, \
            VideoWriter(tmp, w - w % 2, h - h % 2, rec.frame_rate or 30.0) as out:
        for k, (index, raw) in enumerate(reader.frames(int(nums[0]), int(nums[-1]) + 1, gray=False)):
            img = cv2.remap(raw, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            cur_from_key = np.linalg.inv(key_from[k])
            for age in range(min(FADE - 1, k), 0, -1):
                layer = img.copy()
                _draw_past(layer, age, cur_from_key @ key_from[k - age], rect, gaze.get(index - age), w, h)
                alpha = 1.0 - age / FADE
                img = cv2.addWeighted(layer, alpha, img, 1 - alpha, 0)
            cv2.polylines(img, [np.round(rect).astype(np.int32)], True, CYAN, 2, cv2.LINE_AA)
            for q in gaze.get(index, np.zeros((0, 2))):
                if _inside(q[None], w, h)[0]:
                    _cross(img, q, BLUE, 6)
            if index >= keyframe:
                for c in rois:
                    poly = apply_in_front(cur_from_key, c)
                    if np.isfinite(poly).all():
                        cv2.polylines(img, [np.round(poly).astype(np.int32)], True, AMBER, 2, cv2.LINE_AA)
            out.write(img[: h - h % 2, : w - w % 2], rec.frame_times[index] - rec.frame_times[int(nums[0])])
            if progress is not None:
                progress(k + 1, len(nums))
    return Path(path)
