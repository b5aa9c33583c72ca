"""Lucas-Kanade flow of points, checked both ways."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["followed"]

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)


def followed(a: NDArray[np.uint8], b: NDArray[np.uint8], pts: NDArray[np.float32],
             guess: NDArray[np.float32], window: int, levels: int,
             fb_max: float) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Where pyramidal Lucas-Kanade (``window`` px, ``levels`` levels) moves the points
    ``pts`` of image ``a`` in image ``b``, started at ``guess``, and which of them hold:
    found both ways, and followed back within ``fb_max`` px of where they started."""
    win = (window, window)
    moved, ok1, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, guess, winSize=win, maxLevel=levels,
                                             criteria=_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    back, ok2, _ = cv2.calcOpticalFlowPyrLK(b, a, moved, pts.copy(), winSize=win, maxLevel=levels,
                                            criteria=_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
    return moved, ok1.ravel().astype(bool) & ok2.ravel().astype(bool) & (fb < fb_max)
