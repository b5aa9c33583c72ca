from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from gazemap import Gaze, Recording, open_recording
from gazemap.camera import THESIS_CAMERA
from gazemap.cli import main
from gazemap.errors import ConsistencyError, FormatError, MissingFileError
from gazemap.recording import describe


@pytest.fixture()
def rec_copy(calm_rec, tmp_path):
    dst = tmp_path / "rec"
    shutil.copytree(calm_rec, dst)
    return dst


def test_native_recording_reads(calm_rec):
    rec = open_recording(calm_rec)
    assert rec.frame_count == 60
    assert rec.camera.model == "fisheye" and rec.size == (320, 180)
    assert abs(rec.frame_rate - 30) < 0.1 and abs(rec.gaze_rate - 120) < 0.5
    assert rec.metadata["device"] == "gazemap synth"
    truth = pd.read_csv(calm_rec / "scene_timestamps.csv")
    np.testing.assert_allclose(rec.frame_times, truth["timestamp"])


def test_frame_times_from_video_when_no_timestamp_file(rec_copy):
    (rec_copy / "scene_timestamps.csv").unlink()
    rec = open_recording(rec_copy)
    assert rec.frame_count == 60
    np.testing.assert_allclose(np.diff(rec.frame_times), 1 / 30, atol=2e-3)


def test_describe_reports_clean_recording(calm_rec):
    summary, problems = describe(open_recording(calm_rec))
    assert summary["frames"] == 60 and summary["camera_model"] == "fisheye"
    assert 0 < summary["low_confidence_share"] < 0.2
    assert [p.kind for p in problems] == []


def test_describe_finds_gaps_and_outside_gaze():
    t = np.arange(100) / 30.0
    t[50:] += 1.0
    gt = np.arange(0, 4.5, 1 / 120)
    gaze = Gaze.from_arrays(gt, np.full(len(gt), 100.0), np.where(gt > 2, 900.0, 50.0))
    rec = Recording("v.mp4", t, gaze, THESIS_CAMERA.scaled(320, 180))
    kinds = {p.kind for p in describe(rec)[1]}
    assert {"frame_gaps", "gaze_outside_frame"} <= kinds


def _write(path, text):
    path.write_text(text)


@pytest.mark.parametrize("edit, error, words", [
    (lambda r: (r / "gaze.csv").unlink(), MissingFileError, "gaze.csv"),
    (lambda r: _write(r / "gaze.csv", "time,x,y\n1,2,3\n"), FormatError, "timestamp"),
    (lambda r: _write(r / "gaze.csv", "timestamp,x,y\n1,2,3\nnan,3,4\n"), FormatError, "NaN"),
    (lambda r: _write(r / "gaze.csv", "timestamp,x,y\n1,2,3\n2,,4\n"), FormatError, "row 2"),
    (lambda r: _write(r / "gaze.csv", "timestamp,x,y\n1,2,3\n0.5,3,4\n"), FormatError, "order"),
    (lambda r: _write(r / "gaze.csv", "timestamp,x,y\n1,abc,3\n"), FormatError, "numeric"),
    (lambda r: _write(r / "scene_timestamps.csv",
                      "frame,timestamp\n" + "".join(f"{i},{i / 30}\n" for i in range(80))),
     ConsistencyError, "shorter"),
    (lambda r: _write(r / "scene_timestamps.csv", "frame,timestamp\n0,1.0\n1,0.5\n"),
     FormatError, "order"),
    (lambda r: _write(r / "camera.json", json.dumps({**json.loads((r / "camera.json").read_text()),
                                                      "width": 1280, "height": 1024})),
     ConsistencyError, "1280x1024"),
    (lambda r: _write(r / "camera.json", "{"), FormatError, "JSON"),
    (lambda r: (r / "scene.mp4").write_bytes((r / "scene.mp4").read_bytes()[:1500]),
     FormatError, "scene.mp4"),
])
def test_bad_input_raises_clear_errors(rec_copy, edit, error, words):
    edit(rec_copy)
    with pytest.raises(error, match=words):
        open_recording(rec_copy)


def test_camera_of_another_scale_is_scaled(rec_copy):
    cam = THESIS_CAMERA.to_dict()
    (rec_copy / "camera.json").write_text(json.dumps(cam))  # 1280x720 for a 320x180 video
    rec = open_recording(rec_copy)
    assert rec.camera.width == 320
    assert any(p.kind == "camera_scaled" for p in describe(rec)[1])


def test_cli_bad_input_is_one_line_and_exit_2(rec_copy):
    (rec_copy / "gaze.csv").write_text("timestamp,x\n1,2\n")
    proc = subprocess.run([sys.executable, "-m", "gazemap.cli", "info", str(rec_copy)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "gaze.csv" in lines[0] and "missing column" in lines[0]
    assert "Traceback" not in proc.stderr


def test_cli_info_prints_summary(calm_rec, capsys):
    assert main(["info", str(calm_rec)]) == 0
    out = capsys.readouterr().out
    for word in ("duration", "frame rate", "gaze rate", "low confidence", "fisheye", "problems"):
        assert word in out


def test_gaze_model_validates():
    with pytest.raises(ValueError):
        Gaze.from_arrays([0.0, 1.0], [1.0, np.nan], [1.0, 1.0], [1.0, 1.0])
    g = Gaze.from_arrays([0.0, 1.0], [1.0, np.nan], [1.0, 1.0], [1.0, 0.0])
    assert len(g) == 2
    with pytest.raises(ValueError):
        Recording("v.mp4", [0.0, 0.0], g, THESIS_CAMERA)
