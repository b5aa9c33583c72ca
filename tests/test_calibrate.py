"""``gazemap calibrate`` on a chessboard video rendered through a known lens."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from gazemap.calibrate import CalibrationConfig, calibrate_video
from gazemap.camera import THESIS_CAMERA, CameraModel
from gazemap.cli import main as cli
from gazemap.synth.motion import rotation
from gazemap.video import VideoWriter

BOARD, SQUARE = (9, 6), 30.0


def _render_board(camera: CameraModel, rot: np.ndarray, t: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """The board (black and white squares, one white square of margin) seen through
    ``camera`` at pose (rot, t): board point p -> camera point rot @ p + t.  ``rays`` are
    the camera's rays of a 2x supersampled pixel grid."""
    o = rot.T @ -t  # camera centre in board coordinates
    d = rays @ rot  # ray directions in board coordinates
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -o[2] / d[:, 2]
        x, y = o[0] + s * d[:, 0], o[1] + s * d[:, 1]
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    s, x, y = (np.nan_to_num(a, nan=-1e9, posinf=-1e9, neginf=-1e9) for a in (s, x, y))
    i, j = np.floor(x / SQUARE), np.floor(y / SQUARE)
    on_board = (s > 0) & (i >= -1) & (i <= cols) & (j >= -1) & (j <= rows)
    inner = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
    val = np.full(len(rays), 90.0)
    val[on_board] = 255.0
    black = on_board & inner & ((i + j) % 2 == 0)
    val[black] = 20.0
    h2, w2 = camera.height * 2, camera.width * 2
    img = val.reshape(h2, w2).astype(np.float32)
    return cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA).astype(np.uint8)


@pytest.fixture(scope="module")
def board_video(tmp_path_factory):
    camera = THESIS_CAMERA.scaled(640, 360)
    fine = THESIS_CAMERA.scaled(1280, 720)
    u, v = np.meshgrid(np.arange(1280), np.arange(720))
    rays = fine.rays_from_raw(np.column_stack([u.ravel(), v.ravel()]))
    rays = np.nan_to_num(rays, nan=0.0)
    rng = np.random.default_rng(3)
    path = tmp_path_factory.mktemp("board") / "board.mp4"
    centre = np.array([BOARD[0] * SQUARE / 2, BOARD[1] * SQUARE / 2, 0])
    with VideoWriter(path, camera.width, camera.height, 30.0, crf=16) as out:
        for k in range(64):
            yaw, pitch = rng.uniform(-0.6, 0.6, 2)
            rot = rotation(np.array(rng.uniform(-0.5, 0.5)), np.array(pitch), np.array(yaw))
            rot = np.asarray(rot).reshape(3, 3)
            # sweep the board centre over the image, out to the fisheye's edges
            az, el = (k % 8 - 3.5) / 3.5 * 0.8, (k // 8 % 6 - 2.5) / 2.5 * 0.5
            direction = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
            t = direction * rng.uniform(560, 720) - rot @ centre
            img = _render_board(camera, rot, t, rays)
            out.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    return path, camera


def test_calibration_recovers_the_known_fisheye(board_video):
    path, truth = board_video
    cal = calibrate_video(path, CalibrationConfig(board=BOARD, square=SQUARE, fisheye=True))
    assert cal.rms < 0.5 and cal.views >= 15 and cal.coverage > 0.5
    # the recovered model reproduces the known projection where the board was seen
    u, v = np.meshgrid(np.linspace(64, 576, 25), np.linspace(36, 324, 15))
    pts = np.column_stack([u.ravel(), v.ravel()])
    rays = truth.rays_from_raw(pts)
    err = np.linalg.norm(cal.camera.raw_from_rays(rays) - pts, axis=1)
    assert np.nanmax(err) < 0.5, np.nanmax(err)


def test_cli_writes_camera_json_and_reports(board_video, tmp_path, capsys):
    path, truth = board_video
    out = tmp_path / "camera.json"
    assert cli(["calibrate", str(path), "--board", "9x6", "--square", "30", "--fisheye",
                "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text and "coverage" in text
    data = json.loads(out.read_text())
    assert data["model"] == "fisheye" and (data["width"], data["height"]) == (640, 360)


def test_a_video_without_the_board_gives_one_line(board_video, capsys):
    path, _ = board_video
    assert cli(["calibrate", str(path), "--board", "7x4"]) == 2
    err = capsys.readouterr().err.strip()
    last = err.splitlines()[-1]  # after the progress bar
    assert "Traceback" not in err and str(path) in last and "7x4 board was found in" in last
