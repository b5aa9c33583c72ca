"""Videos of a mapping: the scene video with gaze and the located references, and a
"reference view" per reference (the reference with the gaze of each moment).

Colours (BGR) of the gaze dot by status: mapped green, occluded orange, not visible
red, low confidence gray.  Reference outlines are drawn in cyan, AOIs in amber, both
bent through the lens model so that they sit on the raw (distorted) scene image.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..camera import CameraModel
from ..errors import CancelledError
from ..geometry import apply_in_front, image_corners, inverse
from ..mapping.aoi import AOI
from ..mapping.result import MappingResult
from ..ownership import owned_file
from ..recording import Recording
from ..video import VideoReader, VideoWriter

__all__ = ["STATUS_COLOURS", "write_scene_video", "write_reference_video", "outline_ref",
           "project_to_raw"]

Array = NDArray[np.floating]  # float32 or float64
Image = NDArray[np.uint8]
Progress = Callable[[int, int], None]
STATUS_COLOURS = {"mapped": (0, 200, 0), "occluded": (0, 140, 255), "off_reference": (189, 103, 148),
                  "not_visible": (0, 0, 255), "low_confidence": (160, 160, 160)}
REFERENCE_COLOUR, AOI_COLOUR, FOOTPRINT_COLOUR = (255, 255, 0), (0, 191, 255), (255, 255, 0)
TRAIL_COLOUR = (0, 230, 255)


def outline_ref(corners: Array, per_edge: int = 24) -> Array:
    """Points along the closed quadrilateral ``corners`` (4, 2), ``per_edge`` per side."""
    c = np.asarray(corners, np.float64).reshape(4, 2)
    s = np.linspace(0, 1, per_edge, endpoint=False)[:, None]
    return np.vstack([c[i] + s * (c[(i + 1) % 4] - c[i]) for i in range(4)] + [c[:1]])


def project_to_raw(ref_pts: Array, ref_from_und: Array, camera: CameraModel, p: Array) -> Array:
    """Reference points into raw scene pixels (NaN where not visible, and all NaN for a
    singular homography)."""
    und = apply_in_front(inverse(ref_from_und), ref_pts)
    with np.errstate(invalid="ignore"):
        far = ~(np.abs(und) < 1e5).all(axis=1)
    und[far] = np.nan
    out = np.full_like(und, np.nan)
    ok = np.isfinite(und).all(axis=1)
    if ok.any():
        out[ok] = camera.raw_from_undistorted(und[ok], p)
    return out


def _polyline(img: Image, pts: Array, colour: tuple[int, int, int], thickness: int) -> None:
    """Draw the finite runs of ``pts`` as open polylines."""
    ok = np.asarray(np.isfinite(pts).all(axis=1), bool)
    run: list[Array] = []
    for p, good in zip(pts, ok, strict=True):
        if good:
            run.append(p)
            continue
        if len(run) > 1:
            cv2.polylines(img, [np.round(np.array(run)).astype(np.int32)], False, colour, thickness,
                          cv2.LINE_AA)
        run = []
    if len(run) > 1:
        cv2.polylines(img, [np.round(np.array(run)).astype(np.int32)], False, colour, thickness,
                      cv2.LINE_AA)


def homographies_by_frame(result: MappingResult) -> dict[str, tuple[NDArray[np.int64], Array]]:
    """Per reference: the frames of its homographies table and their ``ref_from_undistorted``."""
    return {n: _table_homographies(df) for n, df in result.homographies.items()}


def _table_homographies(df: pd.DataFrame) -> tuple[NDArray[np.int64], Array]:
    cols = [f"h{i}{j}" for i in range(3) for j in range(3)]
    return df["frame"].to_numpy(np.int64), df[cols].to_numpy(np.float64).reshape(-1, 3, 3)


def aoi_homographies_by_frame(result: MappingResult,
                              homs: dict) -> list[tuple[AOI, tuple[NDArray[np.int64], Array]]]:
    """Each AOI with the homographies that carry it: its reference's, or in keyframe mode
    its plane's."""
    planes = result.run.get("planes", {})
    out = []
    for a in result.aois:
        table = result.planes.get(a.reference)
        plane = next((p for p, v in planes.items() if a.name in v.get("aois", [])), None)
        if table is not None and plane is not None:
            out.append((a, _table_homographies(table[table["plane"] == plane])))
        else:
            out.append((a, homs[a.reference]))
    return out


def _even(img: Image) -> Image:
    h, w = img.shape[:2]
    return img[: h - h % 2, : w - w % 2]


def _label(img: Image, text: str) -> None:
    """White text on a dark band in the top-left corner."""
    scale = max(0.45, img.shape[1] / 1800)
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(img, (0, 0), (w + 12, h + base + 10), (40, 40, 40), -1)
    cv2.putText(img, text, (6, h + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def _legend(img: Image, entries: list[tuple[str, tuple[int, int, int]]]) -> None:
    """A key of coloured swatches and names on a dark band along the bottom edge."""
    scale = max(0.4, img.shape[1] / 2000)
    (_, h), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    top = img.shape[0] - h - base - 10
    cv2.rectangle(img, (0, top), (img.shape[1], img.shape[0]), (40, 40, 40), -1)
    x = 6
    for text, colour in entries:
        cv2.rectangle(img, (x, top + 5), (x + h, top + 5 + h), colour, -1)
        cv2.putText(img, text, (x + h + 4, top + 5 + h), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255),
                    1, cv2.LINE_AA)
        x += h + 12 + cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0]


def _reference_base(result: MappingResult, ref_image: Image, reference: str, scale: float) -> Image:
    """The reference scaled by ``scale`` with its AOIs outlined and named."""
    base = cv2.resize(ref_image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
        if scale < 1 else ref_image.copy()
    base = _even(base)
    for a in (a for a in result.aois if a.reference == reference):
        corners = np.vstack([a.corners, a.corners[:1]]) * scale
        _polyline(base, corners, AOI_COLOUR, 2)
        tl = np.round(a.corners.min(axis=0) * scale).astype(int)
        cv2.putText(base, a.name, (int(tl[0]) + 4, int(tl[1]) + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    AOI_COLOUR, 1, cv2.LINE_AA)
    return base


class _Frames:
    """The gaze rows of each frame."""

    def __init__(self, result: MappingResult):
        g = result.gaze
        self.rows = g.groupby("frame").indices
        self.status = g["status"].to_numpy(dtype=object)
        self.aoi = g["aoi"].to_numpy(dtype=object)

    def of(self, frame: int) -> NDArray[np.intp]:
        return self.rows.get(frame, np.zeros(0, np.intp))


def _at(homs: tuple[NDArray[np.int64], Array], index: int) -> Array | None:
    """The homography of frame ``index``, None where there is none."""
    nums, hs = homs
    k = int(np.searchsorted(nums, index))
    if k >= len(nums) or nums[k] != index or not np.isfinite(hs[k]).all():
        return None
    return hs[k]


def _draw_scene(img: Image, index: int, t: float, result: MappingResult, homs: dict,
                aoi_homs: list, frames: _Frames, camera: CameraModel, p: Array,
                scene_xy: Array) -> None:
    thick = max(1, img.shape[1] // 640)
    for ref in result.references:
        h_frame = _at(homs[ref.name], index)
        if h_frame is None or ref.name in result.planes:  # a keyframe's outline: no one plane
            continue
        box = outline_ref(image_corners(ref.size))
        _polyline(img, project_to_raw(box, h_frame, camera, p), REFERENCE_COLOUR, thick)
    for a, a_homs in aoi_homs:
        h_frame = _at(a_homs, index)
        if h_frame is not None:
            _polyline(img, project_to_raw(outline_ref(a.corners), h_frame, camera, p), AOI_COLOUR, thick)
    rows = frames.of(index)
    for i in rows:
        colour = STATUS_COLOURS.get(frames.status[i])
        if colour is None or not np.isfinite(scene_xy[i]).all():
            continue
        cv2.circle(img, tuple(int(v) for v in np.round(scene_xy[i])), 4 * thick + 2, colour, -1,
                   cv2.LINE_AA)
    what = ""
    if len(rows):
        i = rows[len(rows) // 2]
        what = frames.aoi[i] or str(frames.status[i]).replace("_", " ")
    _label(img, f"frame {index}  {t:.2f} s  {what}")


def write_scene_video(result: MappingResult, rec: Recording, path: Path,
                      progress: Progress | None = None,
                      cancel: Callable[[], bool] | None = None) -> Path:
    """The scene video of the mapped section with gaze, references and AOIs drawn."""
    homs = homographies_by_frame(result)
    aoi_homs = aoi_homographies_by_frame(result, homs)
    nums = next(iter(homs.values()))[0]
    f0, f1 = int(nums[0]), int(nums[-1]) + 1
    p = np.asarray(result.run["undistorted_camera_matrix"], np.float64)
    frames = _Frames(result)
    assert result.scene_gaze is not None
    scene_xy = result.scene_gaze[["x", "y"]].to_numpy(np.float64)
    t0 = rec.frame_times[0]
    with owned_file(Path(path), "video", ".part.mp4") as tmp, VideoReader(rec.video_path) as reader:
        w, h = rec.size
        with VideoWriter(tmp, w - w % 2, h - h % 2, rec.frame_rate or 30.0) as out:
            for index, img in reader.frames(f0, f1, gray=False):
                if cancel is not None and cancel():
                    raise CancelledError("cancelled by the user")
                img = np.ascontiguousarray(img)
                _draw_scene(img, index, rec.frame_times[index] - t0, result, homs, aoi_homs, frames,
                            rec.camera, p, scene_xy)
                out.write(_even(img), rec.frame_times[index] - rec.frame_times[f0])
                if progress is not None:
                    progress(index - f0 + 1, f1 - f0)
    return Path(path)


def write_reference_video(result: MappingResult, reference: str, path: Path, trail: int = 15,
                          progress: Progress | None = None, max_width: int = 1280) -> Path:
    """The reference with the gaze of each frame (a fading trail of ``trail`` frames) and
    the part of the reference the scene camera sees (its footprint, cyan)."""
    ref = next(r for r in result.references if r.name == reference)
    nums, hs = homographies_by_frame(result)[reference]
    per = result.per_reference[reference]
    xy = per[["x", "y"]].to_numpy(np.float64)
    frames = _Frames(result)
    scale = min(1.0, max_width / ref.size[0])
    base = _reference_base(result, ref.image, reference, scale)
    p = np.asarray(result.run["undistorted_camera_matrix"], np.float64)
    cam = result.run.get("camera", {})
    border = outline_ref(np.array([[0, 0], [cam.get("width", 2 * p[0, 2]), 0],
                                   [cam.get("width", 2 * p[0, 2]), cam.get("height", 2 * p[1, 2])],
                                   [0, cam.get("height", 2 * p[1, 2])]], np.float64))
    fps = float(result.run.get("frame_rate") or 30.0)
    history: list[Array] = []
    legend = [("gaze now", STATUS_COLOURS["mapped"]), (f"gaze, last {trail} frames", TRAIL_COLOUR),
              ("what the scene camera sees", FOOTPRINT_COLOUR), ("AOI", AOI_COLOUR)]
    with owned_file(Path(path), "video", ".part.mp4") as tmp:
        with VideoWriter(tmp, base.shape[1], base.shape[0], fps) as out:
            for k, index in enumerate(nums):
                img = base.copy()
                if np.isfinite(hs[k]).all():
                    _polyline(img, apply_in_front(hs[k], border) * scale, FOOTPRINT_COLOUR, 2)
                rows = frames.of(int(index))
                ok = rows[np.isin(frames.status[rows], ("mapped", "occluded"))]
                history = (history + [xy[ok] * scale])[-trail:]
                for age, pts in reversed(list(enumerate(reversed(history)))):
                    colour = STATUS_COLOURS["mapped"] if age == 0 else TRAIL_COLOUR
                    radius = 6 if age == 0 else max(1, 4 - (4 * age) // trail)
                    for q in pts[np.isfinite(pts).all(axis=1)]:
                        cv2.circle(img, (int(round(q[0])), int(round(q[1]))), radius, colour, -1,
                                   cv2.LINE_AA)
                _label(img, f"{reference}  frame {int(index)}")
                _legend(img, legend)
                out.write(img)
                if progress is not None:
                    progress(k + 1, len(nums))
    return Path(path)
