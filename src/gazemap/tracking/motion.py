"""The view's motion: how far it moved (:class:`MotionGate`), a homography carried on at
the motion of the frames beside it, and the smear motion leaves on a picture."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .state import ChunkState, Context

__all__ = ["MotionGate", "extrapolate", "translation", "line_kernel", "smear_along", "moving_fast"]

Array = NDArray[np.floating]


class MotionGate:
    """How far the view has moved (median sparse flow at quarter resolution, summed) and
    how sharp the frame is (variance of the Laplacian), to tell when a search is worth
    repeating."""

    def __init__(self, width: int, height: int, grid: int = 8):
        self.total = 0.0
        self.step = np.zeros(2)  # the view's motion since the previous frame (px, a vector)
        self.sharpness = 0.0
        self.small: NDArray[np.uint8] | None = None
        self._size = (max(16, width // 4), max(16, height // 4))
        xs = np.linspace(0.1, 0.9, grid) * self._size[0]
        ys = np.linspace(0.1, 0.9, grid) * self._size[1]
        self._pts = np.array([[x, y] for y in ys for x in xs], np.float32).reshape(-1, 1, 2)
        self._prev: NDArray[np.uint8] | None = None
        self._jump = 0.05 * width

    def changed(self, since: NDArray[np.uint8] | None, level: float) -> bool:
        """Whether the view differs from ``since`` by more than ``level`` grey levels."""
        if since is None or self.small is None:
            return True
        return float(cv2.absdiff(self.small, since).mean()) > level

    def update(self, gray: NDArray[np.uint8]) -> None:
        """Take the next frame: its sharpness, its quarter-size view, and the view's motion
        into it (the median flow of a grid of points, added to ``total``)."""
        small = gray
        while small.shape[1] >= 2 * self._size[0] and small.shape[0] >= 2 * self._size[1]:
            small = cv2.resize(small, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        if small.shape[::-1] != self._size:  # halving is OpenCV's fast path: ~7x cheaper
            small = cv2.resize(small, self._size, interpolation=cv2.INTER_AREA)
        self.sharpness = float(cv2.Laplacian(small, cv2.CV_32F).var())
        self.small = small
        if self._prev is not None:
            nxt, ok, _ = cv2.calcOpticalFlowPyrLK(self._prev, small, self._pts, None,
                                                  winSize=(15, 15), maxLevel=3)
            ok = ok.ravel().astype(bool)
            if ok.sum() >= 10:
                v = (nxt - self._pts).reshape(-1, 2)[ok]
                self.total += float(np.median(np.linalg.norm(v, axis=1))) * 4.0
                self.step = np.median(v, axis=0) * 4.0
            else:
                self.total += self._jump
                self.step = np.zeros(2)
        self._prev = small


def extrapolate(later: list[Array]) -> Array | None:
    """``ref_from_frame`` one frame before ``later[0]``, moving as from later[1] to later[0]."""
    if len(later) < 2:
        return later[0] if later else None
    h0, h1 = later[0], later[1]
    try:
        step = np.linalg.inv(h1) @ h0  # frame j+1 -> frame j+2, taken as frame j -> j+1
    except np.linalg.LinAlgError:
        return None
    h = h0 @ step
    return h / h[2, 2]


def translation(v: Array) -> Array:
    """The 2 x 3 affine map moving by ``v`` (px)."""
    return np.array([[1.0, 0.0, v[0]], [0.0, 1.0, v[1]]])


def line_kernel(v: Array) -> NDArray[np.float32]:
    """A normalized kernel averaging along the segment ``v`` (px), centred."""
    n = int(np.ceil(np.hypot(*v))) | 1
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    for t in np.linspace(-0.5, 0.5, 2 * n):
        x, y = c + t * v[0], c + t * v[1]
        k[int(round(y)), int(round(x))] += 1.0
    return k / k.sum()


def smear_along(warped: NDArray[np.uint8], inside: NDArray[np.uint8], blur: Array | None,
                least: float) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The warped reference smeared along ``blur`` (px, a vector) as motion smears the
    frame, and its mask less the edge the smear reaches; unchanged under ``least`` px."""
    if blur is None or np.hypot(*blur) < least:
        return warped, inside
    warped = cv2.filter2D(warped, -1, line_kernel(blur))
    inside = cv2.erode(inside, np.ones((3, 3), np.uint8), iterations=int(np.hypot(*blur) // 2))
    return warped, inside


def moving_fast(ctx: Context, chunk: ChunkState) -> bool:
    """Whether the view moves by ``whole_min_motion_px`` (px@1280) or more per frame."""
    return bool(np.hypot(*chunk.gate.step) >= ctx.cfg.whole_min_motion_px * ctx.px)
