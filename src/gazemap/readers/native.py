"""The native recording folder, which every reader converts into.

::

    scene.mp4               any FFmpeg-readable video (also scene.*)
    scene_timestamps.csv    frame,timestamp  (seconds; optional: else video pts)
    gaze.csv                timestamp,x,y[,confidence]
    camera.json             {"model", "width", "height", "camera_matrix", "dist_coeffs"}
                            (optional: else model "none" at the video's size)

Gaze ``x, y`` may be empty (NaN) only in rows whose confidence is 0.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .._io import atomic_file, check_finite, check_order, read_table
from ..camera import CameraModel, load_camera
from ..errors import ConsistencyError, FormatError, MissingFileError
from ..recording import Gaze, Recording
from ..video import VideoInfo, probe
from . import register

__all__ = ["find_video", "read_native", "write_native", "fit_camera"]

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi", ".webm", ".mjpeg", ".h264")
NOT_VIDEO = {".csv", ".json", ".npy", ".intrinsics", ".extrinsics", ".time", ".pldata", ".raw",
             ".tsv", ".xml", ".txt", ".gz", ".bin", ".part"}


def find_video(folder: Path, stem: str = "scene") -> Path:
    """The video ``<stem>.*`` in ``folder``: one of the usual suffixes first, else any other
    file of that stem that is not a table; a MissingFileError where there is none."""
    for suffix in VIDEO_SUFFIXES:
        candidate = folder / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    others = sorted(p for p in folder.glob(f"{stem}.*") if p.suffix.lower() not in NOT_VIDEO)
    if others:
        return others[0]
    raise MissingFileError(f"no {stem}.* video found", folder)


def _read_frame_times(path: Path, info: VideoInfo) -> np.ndarray:
    if not path.is_file():
        return info.frame_times
    df = read_table(path, ["timestamp"])
    check_finite(df, ["timestamp"], path)
    t = df["timestamp"].to_numpy(dtype=np.float64)
    check_order(t, path, "timestamps", strict=True)
    if info.frame_count < len(t):
        raise ConsistencyError(f"video is shorter than its timestamps: {info.frame_count} "
                               f"frames in {info.path.name} but {len(t)} timestamps", path)
    return t


def _read_gaze(path: Path) -> Gaze:
    df = read_table(path, ["timestamp", "x", "y"])
    if "confidence" in df.columns:
        df = read_table(path, ["timestamp", "x", "y", "confidence"])
        conf = df["confidence"].to_numpy(dtype=np.float64)
    else:
        conf = np.ones(len(df))
    check_finite(df, ["timestamp"], path)
    if not np.all(np.isfinite(conf)) or np.any((conf < 0) | (conf > 1)):
        row = int(np.argmax(~np.isfinite(conf) | (conf < 0) | (conf > 1)))
        raise FormatError(f"confidence must be within 0..1 (data row {row + 1})", path)
    xy = df[["x", "y"]].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(xy).all(axis=1) & (conf > 0)
    if bad.any():
        raise FormatError(f"gaze position is missing or NaN in data row {int(np.argmax(bad)) + 1}"
                          " (allowed only with confidence 0)", path)
    t = df["timestamp"].to_numpy(dtype=np.float64)
    check_order(t, path, "timestamps", strict=False)
    return Gaze(t, xy, conf)


def fit_camera(camera: CameraModel, info: VideoInfo, path: Path) -> tuple[CameraModel, bool]:
    """The camera for the video's size: as is, scaled when only the scale differs,
    else a ConsistencyError naming ``path``."""
    if (camera.width, camera.height) == (info.width, info.height):
        _check_centre(camera, path)
        return camera, False
    same_aspect = abs(camera.width / camera.height - info.width / info.height) < 0.01
    if not same_aspect:
        raise ConsistencyError(f"camera is {camera.width}x{camera.height} but the video "
                               f"{info.path.name} is {info.width}x{info.height}", path)
    scaled = camera.scaled(info.width, info.height)
    _check_centre(scaled, path)
    return scaled, True


def _check_centre(camera: CameraModel, path: Path) -> None:
    """A calibration of another camera or resolution: its principal point lies far from
    the centre of this video's frames (real lenses stay within a few percent)."""
    if camera.model == "none":
        return
    cx, cy = camera.camera_matrix[0, 2], camera.camera_matrix[1, 2]
    w, h = camera.width, camera.height
    if abs(cx - (w - 1) / 2) > 0.2 * w or abs(cy - (h - 1) / 2) > 0.2 * h:
        raise ConsistencyError(f"camera does not fit the video: principal point ({cx:.0f}, {cy:.0f}) "
                               f"is far from the centre of its {w}x{h} frames", path)


def read_native(folder: Path) -> Recording:
    """Read a recording in gazemap's own layout (scene video, ``scene_timestamps.csv``,
    ``gaze.csv`` in scene pixels, optional ``camera.json``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingFileError("recording folder not found", folder)
    video = find_video(folder)
    info = probe(video)
    frame_times = _read_frame_times(folder / "scene_timestamps.csv", info)
    gaze = _read_gaze(folder / "gaze.csv")
    cam_path = folder / "camera.json"
    if cam_path.is_file():
        given = load_camera(cam_path)
        camera, scaled = fit_camera(given, info, cam_path)
        scaled_from = f"{given.width}x{given.height}" if scaled else None
    else:
        camera, scaled_from = CameraModel.ideal(info.width, info.height), None
    meta = {
        "format": "native",
        "device": "unknown",
        "video_frame_count": info.frame_count,
        "video_duration": float(info.frame_times[-1] - info.frame_times[0]) + (
            1.0 / info.fps if info.fps else 0.0),
        "camera_scaled_from": scaled_from,
        "root": str(folder),
    }
    meta.update(_read_meta(folder / "meta.json"))
    return Recording(video, frame_times[: info.frame_count], gaze, camera, meta)


def _read_meta(path: Path) -> dict[str, object]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        raise FormatError("not valid JSON", path) from None
    return {k: v for k, v in data.items() if k in ("device", "source_format", "clock_offset_s")}


def write_native(rec: Recording, folder: Path, video_name: str | None = None) -> None:
    """Write the tables and camera of ``rec`` into ``folder`` (the video is expected to
    be there already, or is referenced by name)."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = pd.DataFrame({"frame": np.arange(rec.frame_count), "timestamp": rec.frame_times})
    gaze = pd.DataFrame({"timestamp": rec.gaze.timestamps, "x": rec.gaze.xy[:, 0],
                         "y": rec.gaze.xy[:, 1], "confidence": rec.gaze.confidence})
    for name, df in (("scene_timestamps.csv", frames), ("gaze.csv", gaze)):
        with atomic_file(folder / name) as tmp:
            df.to_csv(tmp, index=False, float_format="%.9f")
    with atomic_file(folder / "camera.json") as tmp:
        rec.camera.save(tmp)


@register("native", "gazemap's own folder: scene.*, scene_timestamps.csv, gaze.csv, camera.json")
class NativeReader:
    @staticmethod
    def sniff(path: Path) -> bool:
        return path.is_dir() and any(path.glob("scene.*"))

    @staticmethod
    def read(path: Path) -> Recording:
        return read_native(path)
