"""The workbench's scrubbing copy: made where the keyframes lie far apart, frame-exact,
used for the page's images only, and never left half-written."""

from __future__ import annotations

import time as time_module
from pathlib import Path

import cv2
import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.recording import Gaze, Recording
from gazemap.ui.frames import FrameSource
from gazemap.ui.proxy import FOLDER, GOP
from gazemap.video import VideoWriter, probe

W, H, N = 320, 240, 120


def _frame(i: int) -> np.ndarray:
    """A bar whose place says the frame's index: neighbours differ by 2 px of bar."""
    img = np.full((H, W, 3), 40, np.uint8)
    x = 10 + 2 * i
    img[40:200, x:x + 12] = (230, 200, 170)
    return img


def _bar_at(gray: np.ndarray) -> int:
    column = gray[40:200].mean(axis=0)
    return int(np.argmax(column > 120))


def _recording(folder: Path, gop: str) -> Recording:
    video = folder / "scene.mp4"
    with VideoWriter(video, W, H, fps=30.0, crf=18, options={"g": gop, "keyint_min": gop}) as out:
        for i in range(N):
            out.write(_frame(i))
    t = np.arange(N) / 30.0
    return Recording(video, t, Gaze.from_arrays(t, np.full(N, 160.0), np.full(N, 120.0)),
                     CameraModel.ideal(W, H))


def test_long_groups_get_a_frame_exact_copy(tmp_path: Path) -> None:
    rec = _recording(tmp_path, "250")
    assert probe(rec.video_path).longest_gop == N  # one keyframe: every jump decodes from 0
    project = tmp_path / "project"
    frames = FrameSource(rec, scrub_folder=project)
    assert frames.scrub is not None and frames.scrub.wait(60)
    assert frames.scrub_status() == {"state": "ready", "done": N, "total": N, "error": ""}
    copy = frames.scrub.path
    assert copy.parent == project / FOLDER and probe(copy).longest_gop == GOP
    for i in (97, 3, 60, 61, 119, 0):  # jumps back and forth, and a step
        shown = cv2.imdecode(np.frombuffer(frames.jpeg(i), np.uint8), cv2.IMREAD_GRAYSCALE)
        assert shown.shape == (H, W)
        assert _bar_at(shown) == 10 + 2 * i, f"frame {i}"
        exact = cv2.cvtColor(frames.image(i), cv2.COLOR_BGR2GRAY)
        assert _bar_at(exact) == 10 + 2 * i
    assert frames._copy is not None  # the page's images came from the copy
    frames.close()
    # a second opening finds the whole copy and makes none
    made = copy.stat().st_mtime_ns
    again = FrameSource(rec, scrub_folder=project)
    assert again.scrub is not None and again.scrub.wait(30)
    assert again.scrub.state == "ready" and copy.stat().st_mtime_ns == made
    again.close()


def test_short_groups_need_no_copy(tmp_path: Path) -> None:
    rec = _recording(tmp_path, "10")
    frames = FrameSource(rec, scrub_folder=tmp_path / "project")
    assert frames.scrub is not None and frames.scrub.wait(30)
    assert frames.scrub.state == "not needed"
    assert not (tmp_path / "project" / FOLDER).exists()
    assert _bar_at(cv2.imdecode(np.frombuffer(frames.jpeg(77), np.uint8), cv2.IMREAD_GRAYSCALE)) == 164
    frames.close()


def test_closing_mid_copy_leaves_no_part(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = _recording(tmp_path, "250")
    project = tmp_path / "project"
    import gazemap.ui.proxy as proxy

    written = []
    real = proxy.VideoWriter.write

    def slow_write(self, image, time=None):  # slow enough to close it mid-copy
        written.append(1)
        time_module.sleep(0.005)
        real(self, image, time)

    monkeypatch.setattr(proxy.VideoWriter, "write", slow_write)
    frames = FrameSource(rec, scrub_folder=project)
    while len(written) < 5:
        time_module.sleep(0.005)
    frames.close()
    assert frames.scrub is not None and frames.scrub.state == "failed"
    left = [p.name for p in (project / FOLDER).iterdir()] if (project / FOLDER).exists() else []
    assert not [n for n in left if n.endswith(".mp4")], left
    # until a copy exists, the original serves the page
    assert _bar_at(cv2.imdecode(np.frombuffer(frames.jpeg(50), np.uint8), cv2.IMREAD_GRAYSCALE)) == 110
