"""EyeRecToo (the recorder of the thesis's museum data).

- ``Field.mp4`` (also ``Field.*``; MJPEG in mp4), ``FieldData.tsv`` (one row per field
  frame, ``timestamp`` in ms), ``JournalData.tsv`` (``sync.timestamp``,
  ``field.gaze.x/y`` px origin top-left, ``field.gaze.valid``, ``field.undistorted``).
  Both TSVs end every field with a tab.
- ``FieldCalibration.xml`` (OpenCV FileStorage: ``cameraMatrix``, ``distCoeffs``,
  ``imageSize``, ``newCameraMatrix``, ``fishEye``), copied next to the recording by the
  user; without it the video is treated as undistorted (warned).  Gaze flagged
  ``field.undistorted = 1`` is in the undistorted view (``newCameraMatrix``) and is
  carried back to raw pixels.
- ``meta.csv`` (tab key/value with ``start_utc``, ``start_timer``) when present gives the
  offset from the ms timer to Unix time.

Gaze sample times are ``sync.timestamp`` (when EyeRecToo joined the eye and field
data); invalid samples are kept with confidence 0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .._io import read_table
from ..camera import CameraModel
from ..errors import FormatError
from ..recording import Recording
from ..video import probe
from . import register
from ._common import assemble, camera_from_opencv, require
from .native import find_video

__all__ = ["read_eyerectoo", "read_field_calibration"]


def read_field_calibration(path: Path) -> tuple[CameraModel, np.ndarray | None]:
    """The camera and its ``newCameraMatrix`` (the undistorted view) from EyeRecToo's XML."""
    require(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # OpenCV's parser errors surface as either
        raise FormatError("not an OpenCV FileStorage file", path) from None
    try:
        if not fs.isOpened():
            raise FormatError("not an OpenCV FileStorage file", path)
        k, d = fs.getNode("cameraMatrix").mat(), fs.getNode("distCoeffs").mat()
        size_node, new_k = fs.getNode("imageSize"), fs.getNode("newCameraMatrix").mat()
        fisheye = int(fs.getNode("fishEye").real() or 0) == 1
        size = size_node.mat() if size_node.isSeq() is False else None
        if size is None:
            size = np.array([size_node.at(i).real() for i in range(size_node.size())])
    finally:
        fs.release()
    if k is None or d is None or size is None or np.asarray(size).size != 2:
        raise FormatError("needs cameraMatrix, distCoeffs and imageSize", path)
    w, h = (int(v) for v in np.asarray(size).ravel())
    d = np.asarray(d, np.float64).ravel()
    return camera_from_opencv(k, d[:4] if fisheye else d, (w, h), fisheye, path), new_k


def _unix_offset(path: Path) -> float | None:
    if not path.is_file():
        return None
    values: dict[str, str] = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        parts = [p for p in line.split("\t") if p != ""]
        if len(parts) >= 2:
            values[parts[0].strip()] = parts[1].strip()
    try:
        return float(values["start_utc"]) / 1000.0 - float(values["start_timer"]) / 1000.0
    except (KeyError, ValueError):
        return None


def read_eyerectoo(folder: Path) -> Recording:
    """Read an EyeRecToo recording folder: the Field video and its frame times, the journal's
    gaze (milliseconds, field pixels), and the field camera's calibration where there is
    one."""
    folder = Path(folder)
    video = find_video(folder, "Field")
    info = probe(video)
    fd_path = folder / "FieldData.tsv"
    frames = read_table(fd_path, ["timestamp"], sep="\t")["timestamp"].to_numpy(np.float64) / 1000.0
    j_path = folder / "JournalData.tsv"
    j = read_table(j_path, ["sync.timestamp", "field.gaze.x", "field.gaze.y", "field.gaze.valid"],
                       sep="\t")
    t = j["sync.timestamp"].to_numpy(np.float64) / 1000.0
    xy = j[["field.gaze.x", "field.gaze.y"]].to_numpy(np.float64)
    conf = (j["field.gaze.valid"].fillna(0).to_numpy() > 0).astype(np.float64)
    cal_path = folder / "FieldCalibration.xml"
    camera, new_k = read_field_calibration(cal_path) if cal_path.is_file() else (None, None)
    warnings = []
    und = (j["field.undistorted"].fillna(0).to_numpy() > 0) if "field.undistorted" in j.columns \
        else np.zeros(len(j), bool)
    if und.any():
        if camera is None or new_k is None:
            warnings.append("gaze is flagged undistorted but there is no FieldCalibration.xml "
                            "with newCameraMatrix: it is used as raw pixels")
        else:
            xy[und] = camera.raw_from_undistorted(xy[und], np.asarray(new_k, np.float64))
    t0 = frames[0]
    meta: dict[str, Any] = {"format": "eyerectoo", "device": "EyeRecToo", "root": str(folder),
                            "clock": "EyeRecToo timer (ms), gaze and video alike", "clock_offset_s": 0.0,
                            "warnings": warnings}
    offset = _unix_offset(folder / "meta.csv")
    if offset is not None:
        meta["unix_time_offset_s"] = offset + t0
    if len(frames) < info.frame_count:
        meta["warnings"].append(f"FieldData.tsv has {len(frames)} rows for {info.frame_count} frames")
    return assemble(video, frames - t0, t - t0, xy, conf, camera, meta, j_path, cal_path)


@register("eyerectoo", "EyeRecToo recording (Field.mp4, FieldData.tsv, JournalData.tsv, "
          "FieldCalibration.xml)")
class EyeRecTooReader:
    @staticmethod
    def sniff(path: Path) -> bool:
        return path.is_dir() and (path / "JournalData.tsv").is_file() and any(path.glob("Field.*"))

    @staticmethod
    def read(path: Path) -> Recording:
        return read_eyerectoo(path)
