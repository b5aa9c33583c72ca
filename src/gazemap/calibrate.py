"""``gazemap calibrate``: scene camera intrinsics from a video of a chessboard.

The thesis obtained its K and D this way.  Frames are sampled evenly over the video;
in each the board's inner corners are found (``cv2.findChessboardCornersSB``, sub-pixel
accurate and robust to blur).  Views are picked sharpest first, each one only if it
covers image cells no earlier view covered or shows the board at a new place, until
``max_views``; then OpenCV calibrates the fisheye (Kannala-Brandt, ``cv2.fisheye``) or
the pinhole model (k1, k2, p1, p2, k3).  Coverage is the share of the cells of an 8x8
grid over the image that hold a board corner in some used view.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from .camera import CameraModel, Model
from .errors import ConfigError, FormatError
from .ownership import owned_file
from .video import VideoReader, probe

__all__ = ["CalibrationConfig", "Calibration", "find_views", "calibrate_video"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
GRID = 8


@dataclass(frozen=True)
class CalibrationConfig:
    """The settings of a camera calibration from a video of a chessboard
    (:func:`calibrate_video`)."""
    board: tuple[int, int] = (9, 6)
    """Inner corners per row and column (OpenCV's convention)."""
    square: float = 25.0
    """Side of a square (mm; only the extrinsics depend on it)."""
    fisheye: bool = False
    max_candidates: int = 240
    """Frames examined, spread evenly over the video."""
    max_views: int = 40
    """Views used for the calibration."""
    min_views: int = 8
    new_place_px: float = 0.05
    """A view counts as new when its board centre is this share of the width from every
    chosen view's (else it must add coverage)."""


@dataclass
class Calibration:
    """A calibration's outcome: the camera model, its RMS reprojection error (px), the views
    used, the frames examined, and the share of the image the chosen views' boards cover."""
    camera: CameraModel
    rms: float
    """RMS reprojection error of the used corners (px)."""
    views: int
    candidates: int
    coverage: float


@dataclass
class _View:
    index: int
    corners: NDArray[np.float32]
    sharpness: float

    def cells(self, w: int, h: int) -> set[tuple[int, int]]:
        c = self.corners.reshape(-1, 2)
        gx = np.clip((c[:, 0] / w * GRID).astype(int), 0, GRID - 1)
        gy = np.clip((c[:, 1] / h * GRID).astype(int), 0, GRID - 1)
        return set(zip(gx.tolist(), gy.tolist(), strict=True))


def find_views(video: Path, config: CalibrationConfig,
               progress: Callable[[int, int], None] | None = None
               ) -> tuple[list[_View], int, tuple[int, int]]:
    """The chessboard views found in frames spread evenly over ``video`` (at most
    ``config.max_candidates`` examined); returns the views, the number of frames examined
    and the video's size."""
    info = probe(video)
    step = max(1, info.frame_count // config.max_candidates)
    wanted = set(range(0, info.frame_count, step))
    views, seen = [], 0
    with VideoReader(video) as reader:
        for index, gray in reader.frames(0, info.frame_count):
            if index not in wanted:
                continue
            seen += 1
            found, corners = cv2.findChessboardCornersSB(gray, config.board,
                                                         flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
            if found:
                sharp = float(cv2.Laplacian(gray, cv2.CV_64F).var())
                views.append(_View(index, corners.astype(np.float32), sharp))
            if progress is not None:
                progress(seen, len(wanted))
    return views, seen, (info.width, info.height)


def _choose(views: list[_View], size: tuple[int, int], config: CalibrationConfig) -> list[_View]:
    w, h = size
    chosen: list[_View] = []
    covered: set[tuple[int, int]] = set()
    centres: list[Array] = []
    for v in sorted(views, key=lambda v: -v.sharpness):
        cells = v.cells(w, h)
        centre = v.corners.reshape(-1, 2).mean(axis=0)
        new_place = all(np.linalg.norm(centre - c) > config.new_place_px * w for c in centres)
        if cells - covered or new_place:
            chosen.append(v)
            covered |= cells
            centres.append(centre)
        if len(chosen) >= config.max_views:
            break
    return chosen


def _object_points(config: CalibrationConfig) -> NDArray[np.float32]:
    cols, rows = config.board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * config.square
    return np.column_stack([grid, np.zeros(len(grid))]).astype(np.float32)


def _solve(views: list[_View], size: tuple[int, int],
           config: CalibrationConfig) -> tuple[float, Array, Array]:
    obj = _object_points(config)
    objs: list[NDArray[np.floating]]
    imgs: list[NDArray[np.floating]]
    if config.fisheye:
        objs = [obj.reshape(-1, 1, 3).astype(np.float64) for _ in views]
        imgs = [v.corners.reshape(-1, 1, 2).astype(np.float64) for v in views]
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-9)
        rms, k, d, _, _ = cv2.fisheye.calibrate(objs, imgs, size, np.eye(3), np.zeros(4), flags=flags,
                                                criteria=crit)
    else:
        objs = [obj for _ in views]
        imgs = [v.corners.reshape(-1, 1, 2) for v in views]
        rms, k, d, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    return float(rms), np.asarray(k, np.float64), np.asarray(d, np.float64).ravel()


def calibrate_video(video: str | Path, config: CalibrationConfig = CalibrationConfig(),
                    progress: Callable[[int, int], None] | None = None) -> Calibration:
    """Calibrate the scene camera from ``video`` of a chessboard: views found, a distinct set
    chosen, the model fitted (pinhole or fisheye). A board found in too few frames, or a fit
    that fails, raises a FormatError naming the video."""
    video = Path(video)
    if min(config.board) < 2:
        raise ConfigError(f"a board needs at least 2x2 inner corners, not {config.board}")
    views, seen, size = find_views(video, config, progress)
    chosen = _choose(views, size, config)
    if len(chosen) < config.min_views:
        raise FormatError(f"the {config.board[0]}x{config.board[1]} board was found in {len(views)} of "
                          f"{seen} frames examined; at least {config.min_views} distinct views are needed",
                          video)
    try:
        rms, k, d = _solve(chosen, size, config)
    except cv2.error as exc:
        raise FormatError(f"calibration failed ({str(exc).strip().splitlines()[-1][:120]})", video) from None
    covered = set().union(*(v.cells(*size) for v in chosen))
    model: Model = "fisheye" if config.fisheye else "pinhole"
    camera = CameraModel(model, size[0], size[1], k, d)
    return Calibration(camera, rms, len(chosen), seen, len(covered) / GRID**2)


def write_camera(camera: CameraModel, path: Path) -> Path:
    """Write ``camera`` as JSON; a file there that gazemap did not write (a recording's
    own camera.json) is refused, not replaced."""
    with owned_file(Path(path), "calibrate") as tmp:
        camera.save(tmp)
    return Path(path)
