"""Pupil Invisible and Neon: the Pupil Cloud "Timeseries Data + Scene Video" export,
and the native Neon recording as the Companion app writes it.

Cloud export (one folder per recording)
    ``gaze.csv`` (``timestamp [ns], gaze x [px], gaze y [px]``, optional ``worn``),
    ``world_timestamps.csv`` (``timestamp [ns]``), ``scene_camera.json``
    (``camera_matrix``, ``distortion_coefficients`` or ``dist_coefs``, flat or nested),
    the scene video ``*.mp4``.  Gaze pixels have their origin top-left.
Native Neon recording
    ``Neon Scene Camera v1 psN.mp4`` with ``psN.time`` (little-endian uint64 ns per
    frame); gaze ``gaze_200hz.raw/.time`` when present, else ``gaze psN.raw/.time``
    (float32 x, y scene pixels; uint64 ns); ``worn*.raw`` (uint8, 255 = worn, one per
    gaze sample, a trailing byte tolerated); ``calibration.bin`` (version u1, serial
    6 bytes, scene camera matrix 3x3 f8, 8 distortion coefficients f8, ...).  Only the
    first part's scene video is read; parts whose video is missing (or present but not
    yet supported) are named in a warning.

Times become seconds on the device's UTC clock minus the first scene frame's time
(kept as ``unix_time_offset_s``); gaze and video share that clock.  Not-worn samples
are kept with confidence 0.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from .._io import read_json, read_table
from ..camera import CameraModel
from ..errors import FormatError
from ..recording import Recording
from ..video import probe
from . import register
from ._common import assemble, camera_from_opencv, require

__all__ = ["read_cloud", "read_neon_native", "read_neon_calibration"]

NS = 1e-9


def _cloud_camera(path: Path, size: tuple[int, int]) -> CameraModel | None:
    if not path.is_file():
        return None
    data = read_json(path)
    d = data.get("distortion_coefficients", data.get("dist_coefs"))
    if "camera_matrix" not in data or d is None:
        raise FormatError("needs camera_matrix and distortion_coefficients (or dist_coefs)", path)
    return camera_from_opencv(data["camera_matrix"], d, size, False, path)


def _cloud_video(folder: Path) -> Path:
    videos = sorted(folder.glob("*.mp4"))
    if not videos:
        raise FormatError("no scene video (*.mp4) in the export", folder)
    return videos[0]


def read_cloud(folder: Path) -> Recording:
    """Read a Pupil Cloud download (Invisible or Neon timeseries with its scene video):
    nanosecond clocks turned into seconds from the first frame, gaze in scene pixels, the
    camera from ``scene_camera.json``."""
    folder = Path(folder)
    video = _cloud_video(folder)
    info = probe(video)
    wt_path = folder / "world_timestamps.csv"
    wt = read_table(wt_path, ["timestamp [ns]"])["timestamp [ns]"].to_numpy(np.int64)
    g_path = folder / "gaze.csv"
    g = read_table(g_path, ["timestamp [ns]", "gaze x [px]", "gaze y [px]"])
    if g["timestamp [ns]"].isna().any():
        raise FormatError(f"timestamp missing in data row {int(np.argmax(g['timestamp [ns]'].isna())) + 1}",
                          g_path)
    t0 = int(wt[0])
    t = (g["timestamp [ns]"].to_numpy(np.int64) - t0) * NS
    xy = g[["gaze x [px]", "gaze y [px]"]].to_numpy(np.float64)
    worn = g["worn"].to_numpy() if "worn" in g.columns else np.ones(len(g))
    conf = np.where(np.asarray(worn, np.float64) > 0.5, 1.0, 0.0)
    meta: dict[str, Any] = {"format": "pupil_cloud", "root": str(folder),
                            "device": "Pupil Labs Neon/Invisible (Pupil Cloud export)",
                            "clock": "device UTC (ns), gaze and video alike",
                            "clock_offset_s": 0.0, "unix_time_offset_s": t0 * NS,
                            "not_worn_samples": int((conf == 0).sum())}
    cam_path = folder / "scene_camera.json"
    return assemble(video, (wt - t0) * NS, t, xy, conf, _cloud_camera(cam_path, (info.width, info.height)),
                    meta, g_path, cam_path)


# ----------------------------------------------------------------------- native Neon
_CALIBRATION = np.dtype([("version", "u1"), ("serial", "S6"), ("scene_camera_matrix", "<f8", (3, 3)),
                         ("scene_distortion_coefficients", "<f8", (8,)),
                         ("scene_extrinsics_affine_matrix", "<f8", (4, 4))])


def read_neon_calibration(path: Path, size: tuple[int, int]) -> CameraModel:
    """The scene camera of a Neon ``calibration.bin`` for a video of ``size``."""
    require(path)
    raw = path.read_bytes()
    if len(raw) < _CALIBRATION.itemsize:
        raise FormatError(f"too short for a Neon calibration ({len(raw)} bytes)", path)
    c = np.frombuffer(raw[: _CALIBRATION.itemsize], _CALIBRATION)[0]
    return camera_from_opencv(c["scene_camera_matrix"], c["scene_distortion_coefficients"], size, False,
                              path)


def _u64(path: Path) -> np.ndarray:
    require(path)
    raw = path.read_bytes()
    if len(raw) % 8:
        raise FormatError(f"size {len(raw)} is not a whole number of uint64 times (truncated?)", path)
    return np.frombuffer(raw, "<u8").astype(np.int64)


def _xy(path: Path, n: int) -> np.ndarray:
    require(path)
    raw = path.read_bytes()
    if len(raw) < 8 * n:
        raise FormatError(f"holds {len(raw) // 8} samples but its .time file {n}", path)
    return np.frombuffer(raw[: 8 * n], "<f4").reshape(n, 2).astype(np.float64)


def _parts(folder: Path) -> list[int]:
    found = {int(m.group(1)) for p in folder.glob("Neon Scene Camera v1 ps*.time")
             if (m := re.search(r"ps(\d+)\.time$", p.name))}
    return sorted(found)


def _neon_gaze(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, Path]:
    stem = "gaze_200hz" if (folder / "gaze_200hz.time").is_file() else None
    if stem is not None:
        t = _u64(folder / f"{stem}.time")
        xy = _xy(folder / f"{stem}.raw", len(t))
        worn = [folder / "worn_200hz.raw"]
        path = folder / f"{stem}.raw"
    else:
        ts, xys, worn = [], [], []
        for p in sorted(folder.glob("gaze ps*.time")):
            ts.append(_u64(p))
            xys.append(_xy(p.with_suffix(".raw"), len(ts[-1])))
            worn.append(folder / p.name.replace("gaze", "worn").replace(".time", ".raw"))
        if not ts:
            raise FormatError("no gaze (gaze_200hz.time or gaze psN.time)", folder)
        t, xy, path = np.concatenate(ts), np.vstack(xys), folder / "gaze ps1.raw"
    conf = _worn(worn, len(t))
    return t, xy, conf, path


def _worn(paths: list[Path], n: int) -> np.ndarray:
    if not all(p.is_file() for p in paths):
        return np.ones(n)
    values = np.concatenate([np.fromfile(p, "<u1") for p in paths])
    if len(values) < n:
        return np.ones(n)
    return np.where(values[:n] >= 128, 1.0, 0.0)


def read_neon_native(folder: Path) -> Recording:
    """Read a Neon recording as the Companion app wrote it (``Neon Scene Camera v1 psN`` parts,
    ``gaze psN.raw/.time``, ``calibration.bin``); parts whose scene video is missing are
    named in a warning."""
    folder = Path(folder)
    parts = _parts(folder)
    if not parts:
        raise FormatError("no scene camera times (Neon Scene Camera v1 psN.time)", folder)
    first = parts[0]
    video = require(folder / f"Neon Scene Camera v1 ps{first}.mp4", "scene video of part 1")
    frame_ns = _u64(folder / f"Neon Scene Camera v1 ps{first}.time")
    warnings = []
    later = parts[1:]
    missing = [p for p in later if not (folder / f"Neon Scene Camera v1 ps{p}.mp4").is_file()]
    present = [p for p in later if p not in missing]
    if missing:
        n = sum(len(_u64(folder / f"Neon Scene Camera v1 ps{p}.time")) for p in missing)
        warnings.append(f"multi-part recording: the scene video of part(s) "
                        f"{', '.join(map(str, missing))} is missing ({n} frames); only part {first} is read")
    if present:
        warnings.append(f"multi-part recording: part(s) {', '.join(map(str, present))} are not read yet; "
                        f"only part {first} is")
    info = probe(video)
    t_ns, xy, conf, g_path = _neon_gaze(folder)
    t0 = int(frame_ns[0])
    cal = folder / "calibration.bin"
    camera = read_neon_calibration(cal, (info.width, info.height)) if cal.is_file() else None
    meta: dict[str, Any] = {"format": "neon", "device": "Pupil Labs Neon (native recording)",
                            "root": str(folder), "clock": "device UTC (ns), gaze and video alike",
                            "clock_offset_s": 0.0, "unix_time_offset_s": t0 * NS, "warnings": warnings,
                            "not_worn_samples": int((conf == 0).sum())}
    info_json = folder / "info.json"
    if info_json.is_file():
        data = read_json(info_json)
        meta["device_serial"] = data.get("module_serial_number")
    return assemble(video, (frame_ns - t0) * NS, (t_ns - t0) * NS, xy, conf, camera, meta, g_path, cal)


@register("pupil_cloud", "Pupil Cloud timeseries export of Neon or Invisible (gaze.csv with "
          "'timestamp [ns]', world_timestamps.csv, scene_camera.json, *.mp4)")
class PupilCloudReader:
    @staticmethod
    def sniff(path: Path) -> bool:
        g = path / "gaze.csv"
        if not (path.is_dir() and g.is_file() and (path / "world_timestamps.csv").is_file()):
            return False
        with g.open(encoding="utf-8", errors="replace") as fh:
            return "timestamp [ns]" in fh.readline()

    @staticmethod
    def read(path: Path) -> Recording:
        return read_cloud(path)


@register("neon", "native Neon recording (Neon Scene Camera v1 psN.mp4/.time, gaze*.raw/.time, "
          "calibration.bin)")
class NeonNativeReader:
    @staticmethod
    def sniff(path: Path) -> bool:
        return path.is_dir() and any(path.glob("Neon Scene Camera v1 ps*.time"))

    @staticmethod
    def read(path: Path) -> Recording:
        return read_neon_native(path)
