"""Pieces every device reader shares: assembling a Recording, pixel conventions,
small tolerant file readers.  Nothing here writes, prints or touches the network."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._io import check_order
from ..camera import CameraModel
from ..errors import FormatError, MissingFileError
from ..recording import Gaze, Recording
from ..video import probe

__all__ = ["assemble", "pixels_from_normalized", "read_json_lines", "require",
           "camera_from_opencv"]


def require(path: Path, what: str = "file") -> Path:
    if not path.is_file():
        raise MissingFileError(f"{what} not found", path)
    return path


def pixels_from_normalized(nx: np.ndarray, ny: np.ndarray, size: tuple[int, int],
                           origin_bottom: bool = False) -> np.ndarray:
    """Normalized image coordinates (0..1 from edge to edge) as OpenCV pixel centres."""
    w, h = size
    y = 1.0 - ny if origin_bottom else ny
    return np.column_stack([nx * w - 0.5, y * h - 0.5])


def read_json_lines(path: Path) -> list[dict[str, Any]]:
    """A gzip-compressed (or plain) file of one JSON object per line."""
    require(path)
    opener = gzip.open if path.suffix == ".gz" else open
    out = []
    try:
        with opener(path, "rt", encoding="utf-8") as fh:
            for k, line in enumerate(fh):
                line = line.strip()
                if not line:
                    continue
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    raise FormatError(f"line {k + 1} is not valid JSON", path) from None
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot read ({exc.__class__.__name__}: truncated or not gzip?)",
                          path) from None
    return out


def camera_from_opencv(k: Any, d: Any, size: tuple[int, int], fisheye: bool, path: Path) -> CameraModel:
    """A camera from an OpenCV matrix and coefficients; the model comes from metadata
    (``fisheye``), never from the number of coefficients."""
    try:
        k = np.asarray(k, np.float64).reshape(3, 3)
        d = np.asarray(d, np.float64).ravel()
        return CameraModel("fisheye" if fisheye else "pinhole", int(size[0]), int(size[1]), k, d)
    except (ValueError, TypeError) as exc:
        raise FormatError(f"bad camera calibration ({exc})", path) from None


def assemble(video: Path, frame_times: np.ndarray, t: np.ndarray, xy: np.ndarray, conf: np.ndarray,
             camera: CameraModel | None, meta: dict[str, Any], gaze_path: Path,
             camera_path: Path | None = None) -> Recording:
    """A Recording from device data already on one clock (seconds).

    Gaze without a position gets confidence 0 (kept, flagged); timestamps out of order
    are an error naming ``gaze_path``; a camera for another size of the same aspect is
    scaled, else an error naming ``camera_path``.
    """
    from .native import fit_camera

    info = probe(video)
    warnings = list(meta.get("warnings", []))
    ft = np.asarray(frame_times, np.float64)
    if len(ft) > info.frame_count:
        warnings.append(f"{len(ft)} frame timestamps but {info.frame_count} frames in "
                        f"{video.name}: the extra timestamps are ignored")
        ft = ft[: info.frame_count]
    if len(ft) == 0 or np.any(np.diff(ft) <= 0) or not np.isfinite(ft).all():
        raise FormatError("frame timestamps are missing, NaN or out of order", video)
    t = np.asarray(t, np.float64)
    if not np.isfinite(t).all():
        raise FormatError(f"gaze timestamp missing or NaN in data row {int(np.argmax(~np.isfinite(t))) + 1}",
                          gaze_path)
    check_order(t, gaze_path, "gaze timestamps", strict=False)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    conf = np.clip(np.nan_to_num(np.asarray(conf, np.float64), nan=0.0), 0.0, 1.0)
    conf = np.where(np.isfinite(xy).all(axis=1), conf, 0.0)
    scaled_from = None
    if camera is None:
        camera = CameraModel.ideal(info.width, info.height)
    else:
        given = camera
        camera, scaled = fit_camera(given, info, camera_path or video)
        scaled_from = f"{given.width}x{given.height}" if scaled else None
    meta = dict(meta)
    meta.setdefault("gaze_path", str(gaze_path))
    meta.update({
        "video_frame_count": info.frame_count,
        "video_duration": float(info.frame_times[-1] - info.frame_times[0]) + (
            1.0 / info.fps if info.fps else 0.0),
        "camera_scaled_from": scaled_from,
        "warnings": warnings,
    })
    return Recording(video, ft, Gaze(t, xy, conf), camera, meta)
