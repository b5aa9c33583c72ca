"""Small image helpers shared across modules."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray


def sample_points(image: NDArray, x: NDArray, y: NDArray, border: float | None = None) -> NDArray:
    """Bilinear values of ``image`` at N points, shape (N,) or (N, C).

    ``cv2.remap`` takes maps below 32767 rows, so points are laid out in rows of 1024.
    ``border``: value outside the image (None: replicate the edge).
    """
    n, cols = len(x), 1024
    rows = max(1, -(-n // cols))
    mx = np.full(rows * cols, -1e4, np.float32)
    my = np.full(rows * cols, -1e4, np.float32)
    mx[:n], my[:n] = x, y
    mode = cv2.BORDER_REPLICATE if border is None else cv2.BORDER_CONSTANT
    out = cv2.remap(image, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=mode, borderValue=0 if border is None else border)
    flat = out.reshape(rows * cols, -1)[:n]
    return flat[:, 0] if image.ndim == 2 else flat


def in_mask(mask: NDArray[np.uint8] | None, xy: NDArray) -> NDArray[np.bool_]:
    """Which points (N, 2) fall on a usable pixel (> 0) of ``mask`` (every finite point
    without a mask)."""
    ok = np.isfinite(xy).all(axis=1)
    if mask is None:
        return ok
    h, w = mask.shape
    ix = np.round(np.where(ok, xy[:, 0], -1)).astype(np.int64)
    iy = np.round(np.where(ok, xy[:, 1], -1)).astype(np.int64)
    ok &= (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    ok[ok] = mask[iy[ok], ix[ok]] > 0
    return ok


def inside(xy: NDArray, size: tuple[int, int]) -> NDArray[np.bool_]:
    """Points (N, 2) within an image of ``size`` (W, H), pixel edges at -0.5 and W-0.5."""
    w, h = size
    with np.errstate(invalid="ignore"):
        return (xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5)


def within_grown(xy: NDArray, size: tuple[int, int], reach: float) -> NDArray[np.bool_]:
    """Points (..., 2) within a picture of ``size`` (W, H) grown by ``reach`` times its
    size on every side (its own coordinates, corners at 0 and W, H)."""
    w, h = size
    x, y = xy[..., 0], xy[..., 1]
    with np.errstate(invalid="ignore"):
        return (x >= -reach * w) & (x <= (1 + reach) * w) & (y >= -reach * h) & (y <= (1 + reach) * h)
