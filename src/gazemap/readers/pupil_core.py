"""Pupil Core (and Pupil Invisible through Pupil Player): a Pupil Capture recording
folder or a Pupil Player export (``exports/NNN``).

- Video ``world.mp4``; frame times ``world_timestamps.npy`` (float64 s) or
  ``world_timestamps.csv`` (``# timestamps [seconds],pts``).
- Gaze: ``gaze_positions.csv`` of an export (``gaze_timestamp, confidence, norm_pos_x,
  norm_pos_y``; ``world_index`` is not needed, times say it all, and may start far
  from 0 in a trimmed export), else ``gaze.pldata`` of the recording (msgpack
  ``(topic, payload)`` pairs, payload a msgpack dict with ``timestamp``, ``norm_pos``,
  ``confidence``).  ``norm_pos`` has its origin bottom-left.
- Post-hoc calibration keeps gaze only in Player exports: a recording folder without
  gaze of its own reads its newest export (``exports/NNN`` with the highest number; give
  the export folder to read another), and an export folder without a world video reads
  the video and frame times of the recording two levels up.  Which export was read is
  said in the recording's warnings.
- Camera: ``world.intrinsics`` (msgpack, key ``"(W, H)"`` with ``camera_matrix``,
  ``dist_coefs``, ``cam_type`` fisheye or radial) in the folder or in the recording
  folder above an export.  Without it the video is treated as undistorted (warned).
- Clock: Pupil time (s); ``info.player.json`` gives ``start_time_system_s -
  start_time_synced_s``, the offset to Unix time, kept as ``unix_time_offset_s``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from .._io import read_json, read_table
from ..camera import CameraModel
from ..errors import FormatError, MissingFileError
from ..recording import Recording
from ..video import probe
from . import register
from ._common import assemble, camera_from_opencv, pixels_from_normalized
from .native import find_video

__all__ = ["read_pupil_core"]


def _frame_times(folder: Path) -> tuple[np.ndarray, Path]:
    npy, csv = folder / "world_timestamps.npy", folder / "world_timestamps.csv"
    if npy.is_file():
        try:
            return np.asarray(np.load(npy), np.float64).ravel(), npy
        except (OSError, ValueError):
            raise FormatError("not a readable .npy array (truncated?)", npy) from None
    df = read_table(csv, ["# timestamps [seconds]"])
    return df["# timestamps [seconds]"].to_numpy(np.float64), csv


def _unpack(data: bytes, path: Path) -> Any:
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=False)
    except (ValueError, msgpack.UnpackException, msgpack.ExtraData) as exc:
        raise FormatError(f"not valid msgpack ({exc.__class__.__name__})", path) from None


def _pldata_gaze(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, nxy, conf = [], [], []
    try:
        with path.open("rb") as fh:
            for item in msgpack.Unpacker(fh, raw=False, use_list=False, strict_map_key=False):
                _topic, payload = item
                datum = _unpack(payload, path) if isinstance(payload, bytes) else payload
                t.append(float(datum["timestamp"]))
                nxy.append(datum.get("norm_pos") or (np.nan, np.nan))
                conf.append(float(datum.get("confidence", 1.0)))
    except (ValueError, KeyError, TypeError, msgpack.UnpackException) as exc:
        raise FormatError(f"not a Pupil .pldata file ({exc.__class__.__name__})", path) from None
    return np.asarray(t), np.asarray(nxy, np.float64).reshape(-1, 2), np.asarray(conf)


def _csv_gaze(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    df = read_table(path, ["gaze_timestamp", "confidence", "norm_pos_x", "norm_pos_y"])
    return (df["gaze_timestamp"].to_numpy(np.float64),
            df[["norm_pos_x", "norm_pos_y"]].to_numpy(np.float64), df["confidence"].to_numpy(np.float64))


def _intrinsics_path(folder: Path) -> Path | None:
    for candidate in (folder / "world.intrinsics", folder.parent.parent / "world.intrinsics"):
        if candidate.is_file():
            return candidate
    return None


def _camera(path: Path | None, size: tuple[int, int]) -> CameraModel | None:
    if path is None:
        return None
    data = _unpack(path.read_bytes(), path)
    if not isinstance(data, dict):
        raise FormatError("expected a msgpack map", path)
    entries = {k: v for k, v in data.items() if isinstance(v, dict) and "camera_matrix" in v}
    if not entries:
        raise FormatError("holds no camera_matrix", path)
    entry = entries.get(f"({size[0]}, {size[1]})") or next(iter(entries.values()))
    res = entry.get("resolution") or size
    cam_type = entry.get("cam_type", "radial")
    if cam_type not in ("fisheye", "radial"):
        raise FormatError(f"unknown cam_type {cam_type!r} (expected fisheye or radial)", path)
    d = np.asarray(entry.get("dist_coefs", []), np.float64).ravel()
    if cam_type == "fisheye":
        d = d[:4]
    return camera_from_opencv(entry["camera_matrix"], d, (int(res[0]), int(res[1])),
                              cam_type == "fisheye", path)


def _has_world(folder: Path) -> bool:
    return (any(folder.glob("world.*")) and
            any((folder / n).is_file() for n in ("world_timestamps.npy", "world_timestamps.csv")))


def _exports(folder: Path) -> list[Path]:
    """A recording's Player exports that hold gaze, oldest first."""
    found = [p.parent for p in (folder / "exports").glob("*/gaze_positions.csv")]
    return sorted(found, key=lambda p: (not p.name.isdigit(), int(p.name) if p.name.isdigit() else 0,
                                        p.name))


def _sources(folder: Path) -> tuple[Path, Path, list[str]]:
    """The folder holding the world video and its frame times, the gaze file, and notes
    on where they were found (see the module docstring)."""
    world = folder if _has_world(folder) else folder.parent.parent
    if not _has_world(world):
        raise MissingFileError("no world video with world_timestamps found here or in the "
                               "recording two levels up", folder)
    for name in ("gaze_positions.csv", "gaze.pldata"):
        if (folder / name).is_file():
            notes = [] if world == folder else [f"world video and frame times read from the recording "
                                                f"{world}"]
            return world, folder / name, notes
    exports = _exports(folder)
    if not exports:
        raise MissingFileError("no gaze: neither gaze_positions.csv, gaze.pldata nor a Player "
                               "export (exports/NNN/gaze_positions.csv)", folder)
    newest = exports[-1]
    return world, newest / "gaze_positions.csv", [
        f"gaze read from Pupil Player export {newest.name} (the newest of {len(exports)}; give "
        f"the export folder to read another)"]


def read_pupil_core(folder: Path) -> Recording:
    """Read a Pupil Core recording (Pupil Capture's ``gaze.pldata``, or a Player export's
    ``gaze_positions.csv``): normalized gaze with its origin at the bottom turned into
    world-video pixels, on Pupil time."""
    folder = Path(folder)
    world, gaze_path, notes = _sources(folder)
    video = find_video(world, "world")
    frame_times, _ = _frame_times(world)
    info = probe(video)
    size = (info.width, info.height)
    csv = gaze_path.suffix == ".csv"
    t, nxy, conf = _csv_gaze(gaze_path) if csv else _pldata_gaze(gaze_path)
    xy = pixels_from_normalized(nxy[:, 0], nxy[:, 1], size, origin_bottom=True)
    cam_path = _intrinsics_path(folder)
    meta: dict[str, Any] = {"format": "pupil_core", "device": "Pupil Labs (Pupil Capture/Player)",
                            "root": str(folder), "clock": "Pupil time (s), gaze and video alike",
                            "clock_offset_s": 0.0, "warnings": notes}
    info_json = folder / "info.player.json"
    if not info_json.is_file():
        info_json = folder.parent.parent / "info.player.json"
    if info_json.is_file():
        data = read_json(info_json)
        if "start_time_system_s" in data and "start_time_synced_s" in data:
            meta["unix_time_offset_s"] = float(data["start_time_system_s"]) - float(
                data["start_time_synced_s"])
    return assemble(video, frame_times, t, xy, conf, _camera(cam_path, size), meta, gaze_path, cam_path)


@register("pupil_core", "Pupil Capture recording or Pupil Player export (world.mp4, "
          "world_timestamps, gaze_positions.csv or gaze.pldata, world.intrinsics)")
class PupilCoreReader:
    @staticmethod
    def sniff(path: Path) -> bool:
        if not path.is_dir():
            return False
        gaze = any((path / n).is_file() for n in ("gaze_positions.csv", "gaze.pldata"))
        if _has_world(path):
            return gaze or bool(_exports(path))
        return gaze and path.parent.name == "exports" and _has_world(path.parent.parent)

    @staticmethod
    def read(path: Path) -> Recording:
        return read_pupil_core(path)
