"""Re-package a recording in each device's documented layout (test fixtures only).

Each function takes a :class:`~gazemap.recording.Recording` and a folder, copies the
scene video and writes the device's files as formats.md describes them.  Samples with
confidence below 0.6 are written as the device's "invalid" (not worn, empty data,
s = 1, valid = 0).
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import cv2
import msgpack
import numpy as np
import pandas as pd

from gazemap.export.eyetrace import JOURNAL_COLUMNS, write_journal
from gazemap.recording import Recording

BASE_NS = 1_728_546_108_163_313_160
PUPIL_EPOCH = 6543.21


def _rel(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    t0 = rec.frame_times[0]
    return rec.frame_times - t0, rec.gaze.timestamps - t0


def _normalized(rec: Recording, bottom: bool) -> np.ndarray:
    w, h = rec.size
    nx = (rec.gaze.xy[:, 0] + 0.5) / w
    ny = (rec.gaze.xy[:, 1] + 0.5) / h
    return np.column_stack([nx, 1 - ny if bottom else ny])


def _valid(rec: Recording) -> np.ndarray:
    return rec.gaze.confidence >= 0.6


def _ns(seconds: np.ndarray) -> np.ndarray:
    return BASE_NS + np.round(seconds * 1e9).astype(np.int64)


def _pupil_intrinsics(rec: Recording) -> bytes:
    cam = rec.camera
    entry = {"camera_matrix": cam.camera_matrix.tolist(), "dist_coefs": [cam.dist_coeffs.tolist()],
             "resolution": [cam.width, cam.height],
             "cam_type": "fisheye" if cam.model == "fisheye" else "radial"}
    return msgpack.packb({"version": 1, f"({cam.width}, {cam.height})": entry})


def pupil_export(rec: Recording, root: Path, first_index: int = 1910) -> Path:
    """A Pupil Capture folder with world.intrinsics and an export exports/000."""
    export = root / "exports" / "000"
    export.mkdir(parents=True)
    (root / "world.intrinsics").write_bytes(_pupil_intrinsics(rec))
    shutil.copy(rec.video_path, export / "world.mp4")
    ft, gt = _rel(rec)
    (export / "world_timestamps.csv").write_text(
        "# timestamps [seconds],pts\n" + "".join(f"{t + PUPIL_EPOCH:.9f},{k * 3000}\n"
                                                 for k, t in enumerate(ft)))
    n = _normalized(rec, bottom=True)
    idx = np.searchsorted(ft, gt).clip(0, len(ft) - 1) + first_index
    pd.DataFrame({"gaze_timestamp": gt + PUPIL_EPOCH, "world_index": idx,
                  "confidence": rec.gaze.confidence, "norm_pos_x": n[:, 0], "norm_pos_y": n[:, 1],
                  "base_data": "", "gaze_point_3d_x": ""}).to_csv(export / "gaze_positions.csv",
                                                                    index=False, float_format="%.12g")
    return export


def pupil_recording(rec: Recording, root: Path) -> Path:
    """A Pupil Capture recording folder with gaze.pldata."""
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "world.mp4")
    ft, gt = _rel(rec)
    np.save(root / "world_timestamps.npy", ft + PUPIL_EPOCH)
    (root / "world.intrinsics").write_bytes(_pupil_intrinsics(rec))
    n = _normalized(rec, bottom=True)
    with (root / "gaze.pldata").open("wb") as fh:
        for t, p, c in zip(gt + PUPIL_EPOCH, n, rec.gaze.confidence, strict=True):
            datum = {"topic": "gaze.2d.0.", "timestamp": float(t), "norm_pos": [float(p[0]), float(p[1])],
                     "confidence": float(c)}
            fh.write(msgpack.packb(("gaze.2d.0.", msgpack.packb(datum))))
    np.save(root / "gaze_timestamps.npy", gt + PUPIL_EPOCH)
    (root / "info.player.json").write_text(json.dumps({"start_time_synced_s": PUPIL_EPOCH,
                                                        "start_time_system_s": 1.7e9}))
    return root


def cloud(rec: Recording, root: Path, nested: bool = True) -> Path:
    """A Pupil Cloud timeseries export (Neon)."""
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "2024-10-10_09-41-45-1829668d.mp4")
    ft, gt = _rel(rec)
    ids = {"section id": "s1", "recording id": "r1"}
    pd.DataFrame({**ids, "timestamp [ns]": _ns(ft)}).to_csv(root / "world_timestamps.csv", index=False)
    pd.DataFrame({**ids, "timestamp [ns]": _ns(gt), "gaze x [px]": rec.gaze.xy[:, 0],
                  "gaze y [px]": rec.gaze.xy[:, 1], "worn": _valid(rec).astype(int),
                  "fixation id": "", "blink id": "", "azimuth [deg]": 0.0, "elevation [deg]": 0.0}
                 ).to_csv(root / "gaze.csv", index=False, float_format="%.6f")
    d = np.zeros(8)
    d[: len(rec.camera.dist_coeffs)] = rec.camera.dist_coeffs
    key = "dist_coefs" if nested else "distortion_coefficients"
    (root / "scene_camera.json").write_text(json.dumps({
        "camera_matrix": rec.camera.camera_matrix.tolist(), key: [d.tolist()] if nested else d.tolist()}))
    return root


def neon_native(rec: Recording, root: Path, missing_parts: bool = True) -> Path:
    """A native Neon recording: part 1 with video; parts 2 (and 3) with times only."""
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "Neon Scene Camera v1 ps1.mp4")
    ft, gt = _rel(rec)
    _ns(ft).astype("<u8").tofile(root / "Neon Scene Camera v1 ps1.time")
    if missing_parts:
        _ns(ft + 100.0).astype("<u8").tofile(root / "Neon Scene Camera v1 ps2.time")
    _ns(gt).astype("<u8").tofile(root / "gaze ps1.time")
    rec.gaze.xy.astype("<f4").tofile(root / "gaze ps1.raw")
    worn = np.where(_valid(rec), 255, 0).astype("<u1")
    np.append(worn, 10).astype("<u1").tofile(root / "worn ps1.raw")
    d = np.zeros(8)
    d[: len(rec.camera.dist_coeffs)] = rec.camera.dist_coeffs
    dtype = np.dtype([("version", "u1"), ("serial", "S6"), ("k", "<f8", (3, 3)), ("d", "<f8", (8,)),
                      ("e", "<f8", (4, 4))])
    cal = np.zeros(1, dtype)
    cal["version"], cal["serial"], cal["k"], cal["d"] = 1, b"404641", rec.camera.camera_matrix, d
    (root / "calibration.bin").write_bytes(cal.tobytes() + bytes(200))
    (root / "info.json").write_text(json.dumps({"module_serial_number": "404641"}))
    return root


def g3(rec: Recording, root: Path) -> Path:
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "scenevideo.mp4")
    k, d = rec.camera.camera_matrix, np.zeros(5)
    d[: len(rec.camera.dist_coeffs)] = rec.camera.dist_coeffs[:5]
    cal = {"focal-length": [k[0, 0], k[1, 1]], "principal-point": [k[0, 2], k[1, 2]],
           "radial-distortion": [d[0], d[1], d[4]], "tangential-distortion": [d[2], d[3]],
           "skew": k[0, 1], "position": [0, 0, 0], "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
           "resolution": [rec.camera.width, rec.camera.height]}
    (root / "recording.g3").write_text(json.dumps({"uuid": "x", "scenecamera": {
        "file": "scenevideo.mp4", "camera-calibration": cal}}))
    _, gt = _rel(rec)
    n = _normalized(rec, bottom=False)
    with gzip.open(root / "gazedata.gz", "wt") as fh:
        for t, p, ok in zip(gt, n, _valid(rec), strict=True):
            data = {"gaze2d": [float(p[0]), float(p[1])], "gaze3d": [0, 0, 1]} if ok else {}
            fh.write(json.dumps({"type": "gaze", "timestamp": float(t), "data": data}) + "\n")
    return root


def g2(rec: Recording, root: Path, device_t0_us: int = 3_170_660_907) -> Path:
    seg = root / "segments" / "1"
    seg.mkdir(parents=True)
    shutil.copy(rec.video_path, seg / "fullstream.mp4")
    (root / "recording.json").write_text("{}")
    ft, gt = _rel(rec)
    n = _normalized(rec, bottom=False)
    lines = []
    for vts in np.arange(0.0, ft[-1] + 1.0, 0.5):  # video sync packets twice a second
        lines.append({"ts": int(device_t0_us + round(vts * 1e6)), "s": 0, "vts": int(round(vts * 1e6))})
    for k, (t, p, ok) in enumerate(zip(gt, n, _valid(rec), strict=True)):
        ts = int(device_t0_us + round(t * 1e6))
        lines.append({"ts": ts, "s": 0 if ok else 1, "gidx": k, "gp": [float(p[0]), float(p[1])]})
        lines.append({"ts": ts, "s": 0, "gidx": k, "eye": "left", "pd": 3.1})
    lines.sort(key=lambda d: d["ts"])
    with gzip.open(seg / "livedata.json.gz", "wt") as fh:
        fh.write("".join(json.dumps(d) + "\n" for d in lines))
    return root


def eyerectoo(rec: Recording, root: Path, timer_ms: float = 905708.0) -> Path:
    """An EyeRecToo folder; every other sample is written in the undistorted view."""
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "Field.mp4")
    ft, gt = _rel(rec)
    cam = rec.camera
    new_k = cam.undistorted_camera_matrix(1.0)
    fs = cv2.FileStorage(str(root / "FieldCalibration.xml"), cv2.FILE_STORAGE_WRITE)
    fs.write("cameraMatrix", cam.camera_matrix)
    d = cam.dist_coeffs if cam.model == "fisheye" else np.pad(cam.dist_coeffs, (0, 8 - len(cam.dist_coeffs)))
    fs.write("distCoeffs", d.reshape(-1, 1))
    fs.write("imageSize", (cam.width, cam.height))
    fs.write("newCameraMatrix", new_k)
    fs.write("sampleCount", 40)
    fs.write("coverage", 0.8)
    fs.write("rms", 0.3)
    fs.write("fishEye", 1 if cam.model == "fisheye" else 0)
    fs.release()
    field = pd.DataFrame({"timestamp": [f"{v:.3f}" for v in ft * 1000 + timer_ms]})
    for c in JOURNAL_COLUMNS[2:15]:
        field[c.removeprefix("field.")] = ""
    write_journal(field, root / "FieldData.tsv")
    xy = rec.gaze.xy.copy()
    und = np.arange(len(xy)) % 2 == 1
    xy[und] = cam.undistorted_from_raw(xy[und], new_k)
    journal = pd.DataFrame({c: "" for c in JOURNAL_COLUMNS}, index=range(len(xy)))
    journal["sync.timestamp"] = [f"{v:.4f}" for v in gt * 1000 + timer_ms]
    journal["field.timestamp"] = journal["sync.timestamp"]
    journal["field.gaze.x"] = [f"{v:.6f}" for v in xy[:, 0]]
    journal["field.gaze.y"] = [f"{v:.6f}" for v in xy[:, 1]]
    journal["field.gaze.valid"] = _valid(rec).astype(int).astype(str)
    journal["field.undistorted"] = und.astype(int).astype(str)
    write_journal(journal, root / "JournalData.tsv")
    (root / "meta.csv").write_text(f"start_utc\t1700000000000\t\nstart_timer\t{timer_ms}\t\n")
    return root


def generic(rec: Recording, root: Path) -> Path:
    """A gaze CSV in ms with normalized bottom-left positions, beside the video."""
    root.mkdir(parents=True)
    shutil.copy(rec.video_path, root / "video.mp4")
    _, gt = _rel(rec)
    n = _normalized(rec, bottom=True)
    pd.DataFrame({"ts_ms": gt * 1000, "gx": n[:, 0], "gy": n[:, 1], "q": rec.gaze.confidence}).to_csv(
        root / "gaze.csv", index=False, float_format="%.12g")
    rec.camera.save(root / "camera.json")
    return root
