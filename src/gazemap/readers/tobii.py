"""Tobii Pro Glasses 3 and Glasses 2 recording folders.

Glasses 3
    ``recording.g3`` (JSON; ``scenecamera.camera-calibration`` with ``focal-length``,
    ``principal-point``, ``radial-distortion`` [k1, k2, k3], ``tangential-distortion``
    [p1, p2], ``skew``, ``resolution``; OpenCV D = [k1, k2, p1, p2, k3], K[0, 1] = skew),
    ``scenevideo.mp4`` and ``gazedata.gz`` (gzip, one JSON object a line:
    ``{"type": "gaze", "timestamp": s, "data": {"gaze2d": [x, y], ...}}``, normalized,
    origin top-left; a missing sample has empty ``data`` — *unverified*, so any sample
    without ``gaze2d`` is kept with confidence 0).  Gaze timestamps are seconds from the
    recording's start on the video's clock.
Glasses 2
    ``segments/1/fullstream.mp4`` and ``segments/1/livedata.json.gz`` (lines such as
    ``{"ts": us, "s": 0, "gidx": n, "gp": [x, y]}``; ``s`` 0 = valid; normalized, top-
    left).  Video sync packets ``{"ts": us, "vts": us}`` give the video time of device
    times: video time = ts - (ts_sync - vts_sync), interpolated between sync packets.
    The G2 scene intrinsics live in ``et.tslv.gz`` (a binary format) and are not read:
    such recordings are treated as undistorted and say so.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .._io import read_json
from ..camera import CameraModel
from ..errors import FormatError
from ..recording import Recording
from ..video import probe
from . import register
from ._common import assemble, camera_from_opencv, pixels_from_normalized, read_json_lines, require

__all__ = ["read_g3", "read_g2"]


def _g3_camera(path: Path, size: tuple[int, int]) -> CameraModel | None:
    data = read_json(path)
    cal = (data.get("scenecamera") or {}).get("camera-calibration") if isinstance(data, dict) else None
    if not cal:
        return None
    try:
        f, c = cal["focal-length"], cal["principal-point"]
        k1, k2, k3 = cal["radial-distortion"]
        p1, p2 = cal["tangential-distortion"]
        skew = float(cal.get("skew", 0.0))
        res = cal.get("resolution") or size
    except (KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"bad scenecamera.camera-calibration ({exc.__class__.__name__}: {exc})",
                          path) from None
    k = [[f[0], skew, c[0]], [0.0, f[1], c[1]], [0.0, 0.0, 1.0]]
    return camera_from_opencv(k, [k1, k2, p1, p2, k3], (int(res[0]), int(res[1])), False, path)


def _normalized_gaze(items: list[tuple[float, Any]], size: tuple[int, int]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.array([i[0] for i in items], np.float64)
    nxy = np.full((len(items), 2), np.nan)
    for k, (_, g) in enumerate(items):
        if isinstance(g, list | tuple) and len(g) == 2:
            nxy[k] = g
    conf = np.isfinite(nxy).all(axis=1).astype(np.float64)
    return t, pixels_from_normalized(nxy[:, 0], nxy[:, 1], size), conf


def read_g3(folder: Path) -> Recording:
    """Read a Tobii Pro Glasses 3 recording: ``scenevideo.mp4``, ``gazedata.gz`` (normalized
    gaze2d) and the scene camera of ``recording.g3``."""
    folder = Path(folder)
    video = require(folder / "scenevideo.mp4", "scene video")
    info = probe(video)
    size = (info.width, info.height)
    g_path = folder / "gazedata.gz"
    items = []
    for line in read_json_lines(g_path):
        if line.get("type", "gaze") != "gaze" or "timestamp" not in line:
            continue
        data = line.get("data") or {}
        items.append((float(line["timestamp"]), data.get("gaze2d")))
    t, xy, conf = _normalized_gaze(items, size)
    cam_path = folder / "recording.g3"
    meta = {"format": "tobii_g3", "device": "Tobii Pro Glasses 3", "root": str(folder),
            "clock": "seconds from the recording start, gaze and video alike", "clock_offset_s": 0.0}
    return assemble(video, info.frame_times - info.frame_times[0], t - info.frame_times[0], xy, conf,
                    _g3_camera(cam_path, size), meta, g_path, cam_path)


def _g2_sync(packets: list[dict[str, Any]], path: Path) -> tuple[np.ndarray, np.ndarray]:
    sync = [(p["ts"], p["vts"]) for p in packets if "vts" in p and "ts" in p]
    if not sync:
        raise FormatError("no video sync packets (vts): gaze cannot be put on the video clock", path)
    ts, vts = np.array(sync, np.float64).T
    order = np.argsort(ts)
    return ts[order], (ts - vts)[order]


def read_g2(folder: Path) -> Recording:
    """Read a Tobii Pro Glasses 2 recording (segment 1): ``fullstream.mp4`` and
    ``livedata.json.gz``, its gaze put on the video's clock by the video-time sync packets."""
    folder = Path(folder)
    seg = folder / "segments" / "1"
    video = require(seg / "fullstream.mp4", "scene video")
    info = probe(video)
    size = (info.width, info.height)
    g_path = seg / "livedata.json.gz"
    packets = read_json_lines(g_path)
    sync_ts, offset = _g2_sync(packets, g_path)
    gp = [p for p in packets if "gp" in p and "ts" in p]
    gp.sort(key=lambda p: p["ts"])
    ts = np.array([p["ts"] for p in gp], np.float64)
    video_t = (ts - np.interp(ts, sync_ts, offset)) * 1e-6
    items = [(float(v), p["gp"] if p.get("s", 0) == 0 else None) for v, p in zip(video_t, gp, strict=True)]
    t, xy, conf = _normalized_gaze(items, size)
    meta = {"format": "tobii_g2", "device": "Tobii Pro Glasses 2", "root": str(folder),
            "clock": "device clock (us) put on the video clock by vts sync packets",
            "clock_offset_s": float(np.median(offset)) * 1e-6}
    t0 = info.frame_times[0]
    return assemble(video, info.frame_times - t0, t - t0, xy, conf, None, meta, g_path)


@register("tobii_g3", "Tobii Pro Glasses 3 (recording.g3, scenevideo.mp4, gazedata.gz)")
class TobiiG3Reader:
    @staticmethod
    def sniff(path: Path) -> bool:
        return path.is_dir() and (path / "recording.g3").is_file()

    @staticmethod
    def read(path: Path) -> Recording:
        return read_g3(path)


@register("tobii_g2", "Tobii Pro Glasses 2 (segments/1/fullstream.mp4, livedata.json.gz)")
class TobiiG2Reader:
    @staticmethod
    def sniff(path: Path) -> bool:
        return path.is_dir() and (path / "segments" / "1" / "livedata.json.gz").is_file()

    @staticmethod
    def read(path: Path) -> Recording:
        return read_g2(path)
