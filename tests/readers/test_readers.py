"""Device readers: fixtures written from the documented layouts, the real recordings in
../shared/data, and the same AOI hits from every re-packaged synthetic recording."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

import packagers as pk
from conftest import SHARED_DATA
from gazemap import open_recording
from gazemap.camera import CameraModel
from gazemap.cli import main as cli
from gazemap.mapping import map_recording
from gazemap.readers import readers
from gazemap.readers.generic import read_generic
from gazemap.recording import Recording, describe
from gazemap.references import load_reference

FISHEYE = {"pupil_export": pk.pupil_export, "pupil_recording": pk.pupil_recording,
           "eyerectoo": pk.eyerectoo}
PINHOLE = {"pupil_cloud": pk.cloud, "neon": pk.neon_native, "tobii_g3": pk.g3,
           "eyerectoo_pinhole": pk.eyerectoo, "pupil_radial": pk.pupil_export}
EXPECTED_FORMAT = {"pupil_export": "pupil_core", "pupil_recording": "pupil_core",
                   "eyerectoo": "eyerectoo", "pupil_cloud": "pupil_cloud", "neon": "neon",
                   "tobii_g3": "tobii_g3", "eyerectoo_pinhole": "eyerectoo", "pupil_radial": "pupil_core",
                   "tobii_g2": "tobii_g2"}


@pytest.fixture(scope="module")
def fisheye_dir(small):
    return small


@pytest.fixture(scope="module")
def pinhole_dir(tmp_path_factory):
    from gazemap.synth import SynthOptions, synthesize

    out = tmp_path_factory.mktemp("pinhole") / "calm"
    return synthesize(out, SynthOptions(scene="calm", seconds=3.0, width=640, height=360, seed=5,
                                        lens="pinhole"))


PTS_TIMED = {"tobii_g3", "tobii_g2", "generic"}
"""Formats without frame timestamps: frame times are the video's presentation times, which
in the synthetic clips round the jittered camera times to a regular 30 Hz (< 1 ms)."""


def _same_recording(a: Recording, b: Recording, camera: bool = True) -> None:
    atol = 1.1e-3 if b.metadata["format"] in PTS_TIMED else 1e-6
    np.testing.assert_allclose(a.frame_times - a.frame_times[0], b.frame_times - b.frame_times[0],
                               atol=atol)
    np.testing.assert_allclose(a.gaze.timestamps - a.frame_times[0], b.gaze.timestamps - b.frame_times[0],
                               atol=2e-6)
    ok = a.gaze.confidence >= 0.6
    np.testing.assert_array_equal(ok, b.gaze.confidence >= 0.6)
    np.testing.assert_allclose(a.gaze.xy[ok], b.gaze.xy[ok], atol=2e-3)
    if camera:
        assert a.camera.model == b.camera.model
        np.testing.assert_allclose(a.camera.camera_matrix, b.camera.camera_matrix, atol=1e-9)
        n = len(a.camera.dist_coeffs)
        np.testing.assert_allclose(b.camera.dist_coeffs[:n], a.camera.dist_coeffs, atol=1e-12)
        assert not np.any(b.camera.dist_coeffs[n:])


def _same_hits(got: np.ndarray, expected: np.ndarray, fmt: str) -> None:
    """Identical AOI hits; where frame times differ by < 1 ms (PTS_TIMED) the blend of the
    frames around a sample shifts by a hair, so a sample on an AOI's edge may flip."""
    if fmt in PTS_TIMED:
        assert (got == expected).mean() >= 0.995, fmt
    else:
        np.testing.assert_array_equal(got, expected, err_msg=fmt)


def _package(name: str, rec: Recording, root: Path) -> Path:
    func = {**FISHEYE, **PINHOLE, "tobii_g2": pk.g2}[name]
    out = func(rec, root / name)
    return out


def _hits(rec: Recording, rec_dir: Path) -> np.ndarray:
    refs = [load_reference(p) for p in sorted((rec_dir / "references").glob("*.png"))]
    return map_recording(rec, refs).gaze["aoi"].to_numpy()


@pytest.mark.parametrize("lens, names", [("fisheye", sorted(FISHEYE)), ("pinhole", sorted(PINHOLE))])
def test_repackaged_recordings_read_back_and_map_to_the_same_aoi_hits(lens, names, fisheye_dir,
                                                                      pinhole_dir, tmp_path):
    rec_dir = fisheye_dir if lens == "fisheye" else pinhole_dir
    native = open_recording(rec_dir)
    expected = _hits(native, rec_dir)
    assert (expected != "").mean() > 0.3  # the clip does look at paintings
    for name in names:
        folder = _package(name, native, tmp_path)
        rec = open_recording(folder)
        assert rec.metadata["format"] == EXPECTED_FORMAT[name], name
        _same_recording(native, rec)
        _same_hits(_hits(rec, rec_dir), expected, rec.metadata["format"])


def test_tobii_g2_syncs_gaze_to_the_video_and_maps_like_an_undistorted_native(fisheye_dir, tmp_path):
    native = open_recording(fisheye_dir)
    rec = open_recording(pk.g2(native, tmp_path / "g2"))
    assert rec.metadata["format"] == "tobii_g2" and rec.camera.model == "none"
    assert rec.metadata["clock_offset_s"] == pytest.approx(3170.660907)
    _same_recording(native, rec, camera=False)
    ideal = Recording(native.video_path, native.frame_times, native.gaze,
                      CameraModel.ideal(*native.size), native.metadata)
    _same_hits(_hits(rec, fisheye_dir), _hits(ideal, fisheye_dir), "tobii_g2")


def test_generic_csv_with_units_and_normalized_bottom_origin(fisheye_dir, tmp_path, capsys):
    native = open_recording(fisheye_dir)
    folder = pk.generic(native, tmp_path / "generic")
    cols = {"time": "ts_ms", "x": "gx", "y": "gy", "confidence": "q"}
    rec = read_generic(folder / "gaze.csv", folder / "video.mp4", folder / "camera.json", cols,
                       "ms", "normalized", "bottom")
    _same_recording(native, rec)
    assert cli(["info", "--gaze", str(folder / "gaze.csv"), "--video", str(folder / "video.mp4"),
                "--columns", "time=ts_ms,x=gx,y=gy,confidence=q", "--time-unit", "ms",
                "--coords", "normalized", "--origin", "bottom"]) == 0
    assert "format: generic" in capsys.readouterr().out
    assert cli(["info", "--gaze", str(folder / "gaze.csv"), "--video", str(folder / "video.mp4"),
                "--columns", "time=nope,x=gx,y=gy"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "gaze.csv" in err and "nope" in err


def test_format_is_detected_and_can_be_forced(fisheye_dir, tmp_path):
    native = open_recording(fisheye_dir)
    folder = pk.pupil_export(native, tmp_path / "p")
    assert open_recording(folder, "pupil_core").metadata["format"] == "pupil_core"
    for name, reader in readers().items():
        assert reader.sniff(folder) == (name == "pupil_core"), name
    with pytest.raises(Exception, match="unknown format"):
        open_recording(folder, "nonsense")


def test_neon_native_warns_about_missing_parts_and_keeps_not_worn_samples(pinhole_dir, tmp_path):
    native = open_recording(pinhole_dir)
    rec = open_recording(pk.neon_native(native, tmp_path / "neon"))
    _, problems = describe(rec)
    assert any("part(s) 2 is missing" in p.message for p in problems)
    assert rec.metadata["not_worn_samples"] == int((native.gaze.confidence < 0.6).sum()) > 0
    assert len(rec.gaze) == len(native.gaze)


# ------------------------------------------------------------------ malformed files
def _break(folder: Path, name: str) -> Path:
    """Damage one file of a packaged recording; returns the damaged path."""
    actions = {
        "truncated_npy": ("world_timestamps.npy", lambda p: p.write_bytes(p.read_bytes()[:70])),
        "pupil_columns": ("gaze_positions.csv",
                          lambda p: p.write_text(p.read_text().replace("norm_pos_x", "nx"))),
        "cloud_nan_time": ("gaze.csv", lambda p: p.write_text(
            p.read_text().replace(p.read_text().splitlines()[3].split(",")[2], "", 1))),
        "cloud_order": ("gaze.csv", lambda p: p.write_text(_swap_rows(p.read_text(), 3, 40))),
        "neon_time": ("gaze ps1.time", lambda p: p.write_bytes(p.read_bytes()[:-3])),
        "neon_calibration": ("calibration.bin", lambda p: p.write_bytes(p.read_bytes()[:50])),
        "g3_gz": ("gazedata.gz", lambda p: p.write_bytes(p.read_bytes()[:200])),
        "g2_sync": ("segments/1/livedata.json.gz", lambda p: _drop_vts(p)),
        "eyerectoo_xml": ("FieldCalibration.xml", lambda p: p.write_text("<opencv_storage><cameraMatrix>")),
        "camera_size": ("scene_camera.json", lambda p: p.write_text(json.dumps({
            "camera_matrix": [[500, 0, 320], [0, 500, 320], [0, 0, 1]], "dist_coefs": [0] * 8}))),
    }
    rel, act = actions[name]
    path = folder / rel
    act(path)
    return path


def _swap_rows(text: str, i: int, j: int) -> str:
    lines = text.splitlines()
    lines[i], lines[j] = lines[j], lines[i]
    return "\n".join(lines) + "\n"


def _drop_vts(path: Path) -> None:
    with gzip.open(path, "rt") as fh:
        lines = [ln for ln in fh if "vts" not in ln]
    with gzip.open(path, "wt") as fh:
        fh.write("".join(lines))


@pytest.mark.parametrize("case, packager, problem", [
    ("truncated_npy", pk.pupil_recording, "not a readable .npy"),
    ("pupil_columns", pk.pupil_export, "missing column(s) norm_pos_x"),
    ("cloud_nan_time", pk.cloud, "timestamp missing in data row 3"),
    ("cloud_order", pk.cloud, "out of order"),
    ("neon_time", pk.neon_native, "not a whole number of uint64"),
    ("neon_calibration", pk.neon_native, "too short for a Neon calibration"),
    ("g3_gz", pk.g3, "truncated or not gzip"),
    ("g2_sync", pk.g2, "no video sync packets"),
    ("eyerectoo_xml", pk.eyerectoo, "FileStorage"),
    ("camera_size", pk.cloud, "camera does not fit the video"),
])
def test_malformed_files_give_one_line_naming_the_file(case, packager, problem, pinhole_dir, tmp_path,
                                                       capsys):
    native = open_recording(pinhole_dir)
    folder = packager(native, tmp_path / case)
    broken = _break(folder, case)
    assert cli(["info", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert str(broken) in err and problem in err, err


# ------------------------------------------------------------------ real recordings
def _shared(name: str) -> Path:
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"{path} is not available (real recordings live in ../shared/data)")
    return path


def test_real_neon_multipart_recording():
    rec = open_recording(_shared("neon_multipart"))
    assert rec.metadata["format"] == "neon" and rec.frame_count == 144 and rec.size == (1600, 1200)
    k = rec.camera.camera_matrix
    np.testing.assert_allclose([k[0, 0], k[1, 1], k[0, 2], k[1, 2]], [889.715, 889.471, 817.061, 612.895],
                               atol=1e-3)
    np.testing.assert_allclose(rec.camera.dist_coeffs, [-0.13114, 0.10892, -0.000152, -0.000253,
                                                        -0.000028, 0.17152, 0.05018, 0.02558], atol=1e-5)
    offset = rec.metadata["unix_time_offset_s"]
    assert offset == pytest.approx(1728546108.163313160, abs=1e-6)
    first = rec.gaze.timestamps[0] + offset
    assert first == pytest.approx(1728546109.222467160, abs=1e-6)
    np.testing.assert_allclose(rec.gaze.xy[0], [822.735, 896.811], atol=1e-3)
    assert len(rec.gaze) == 2659  # gaze_200hz preferred
    _, problems = describe(rec)
    assert any("part(s) 2, 3 is missing" in p.message for p in problems)


def test_real_pupil_player_export_of_invisible(tmp_path):
    folder = _shared("pupil_player_export_invisible")
    rec = open_recording(folder)
    assert rec.metadata["format"] == "pupil_core" and rec.frame_count == 58 and rec.size == (1088, 1080)
    assert rec.camera.model == "none"
    import pandas as pd

    raw = pd.read_csv(folder / "gaze_positions.csv")
    np.testing.assert_allclose(rec.gaze.xy[:, 0], raw["norm_pos_x"] * 1088 - 0.5)
    np.testing.assert_allclose(rec.gaze.xy[:, 1], (1 - raw["norm_pos_y"]) * 1080 - 0.5)
    assert raw["world_index"].iloc[0] == 1910  # ignored: times align gaze with the 58 frames
    assert abs(rec.gaze.timestamps[0] - rec.frame_times[0]) < 0.05
    out = tmp_path / "mapped"
    assert cli(["map", str(folder), "--keyframe", "20", "--out", str(out), "--no-cache"]) == 0
    g = pd.read_csv(out / "gaze.csv")
    # the wearer looks around a still scene: the keyframe is located in every frame; Pupil
    # Player's gaze circle is burned into the frames, so where it differs from the one in
    # the keyframe the image around the gaze does not match and is reported occluded
    assert g["status"].isin(["mapped", "occluded"]).all()
    homs = pd.read_csv(out / "keyframe_20" / "homographies.csv")
    assert (homs["status"] != "lost").all()
