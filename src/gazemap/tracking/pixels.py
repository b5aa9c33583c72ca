"""Operations on image crops that the alignments share: exposure matched, shading
removed, correlation, reduction to a bounded working size, and reference coordinates
read from per-pixel maps."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["match_levels", "correlation", "high_passed", "work_scale", "reduced", "small_from", "reduction",
           "flattened", "wide_blur", "ref_coords"]

Array = NDArray[np.floating]


def match_levels(img: NDArray[np.uint8], like: NDArray[np.uint8],
                 sel: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """``img`` with the mean and spread of ``like`` over ``sel`` (exposure differences)."""
    a = img[sel].astype(np.float32)
    b = like[sel].astype(np.float32)
    gain = b.std() / max(float(a.std()), 1e-3)
    out = (img.astype(np.float32) - a.mean()) * gain + b.mean()
    return np.clip(out, 0, 255).astype(np.uint8)


def correlation(a: NDArray[np.uint8], b: NDArray[np.uint8], xs: NDArray[np.intp], ys: NDArray[np.intp],
                dx: int, dy: int) -> float:
    """Normalized correlation of ``a`` at pixels (xs, ys) with ``b`` at (xs + dx, ys + dy)."""
    x2, y2 = xs + dx, ys + dy
    ok = (x2 >= 0) & (x2 < b.shape[1]) & (y2 >= 0) & (y2 < b.shape[0])
    u = a[ys[ok], xs[ok]].astype(np.float64)
    v = b[y2[ok], x2[ok]].astype(np.float64)
    u, v = u - u.mean(), v - v.mean()
    return float((u * v).sum() / max(np.sqrt((u * u).sum() * (v * v).sum()), 1e-9))


def high_passed(img: NDArray[np.uint8], sigma: float) -> NDArray[np.uint8]:
    """``img`` less its Gaussian blur of ``sigma`` px, around grey 128: fine detail without
    the shading."""
    return cv2.addWeighted(img, 1.0, cv2.GaussianBlur(img, (0, 0), sigma), -1.0, 128)


def work_scale(shape: tuple[int, ...], max_px: int) -> float:
    """The factor (<= 1) that brings an image of ``shape`` to at most ``max_px`` pixels."""
    area = float(shape[0] * shape[1])
    return 1.0 if area <= max_px else float(np.sqrt(max_px / area))


def reduced(images: tuple[NDArray[Any], ...], inside: NDArray[np.uint8],
            scale: float) -> tuple[tuple[NDArray[Any], ...], tuple[NDArray[np.uint8], Array] | None]:
    """``images`` and their mask ``inside`` reduced by ``scale`` (area averaging; the mask
    kept where wholly inside), with ``small_from_crop``, the homography from the crop's
    pixels to the reduced ones (pixel centres at integers); the images as they were and
    None where ``scale`` is 1."""
    if scale >= 1.0:
        return images, None
    hh, ww = inside.shape
    size = (max(1, int(ww * scale)), max(1, int(hh * scale)))
    sx, sy = size[0] / ww, size[1] / hh
    small = tuple(cv2.resize(img, size, interpolation=cv2.INTER_AREA) for img in images)
    mask = (cv2.resize(inside, size, interpolation=cv2.INTER_AREA) >= 255).astype(np.uint8) * 255
    return small, (mask, small_from(sx, sy))


def small_from(sx: float, sy: float) -> Array:
    """The homography from an image's pixels to those of its reduction by ``sx``, ``sy``
    (area averaging: pixel centres at integers in both)."""
    return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1]])


def reduction(small_from_crop: Array | None) -> float:
    """The linear factor of a reduction :func:`small_from` gives (1 for None, no reduction):
    the geometric mean of its two axes'."""
    return 1.0 if small_from_crop is None else float(np.sqrt(small_from_crop[0, 0] * small_from_crop[1, 1]))


def flattened(img: NDArray[np.uint8], sigma: float) -> NDArray[np.float32]:
    """``img`` over its Gaussian blur of ``sigma`` px: the shading of a lens's vignetting
    (a gain that changes slowly across the view) divided out."""
    f = img.astype(np.float32)
    return (f / np.maximum(wide_blur(f, sigma), 1.0)).astype(np.float32, copy=False)


def wide_blur(img: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
    """Gaussian blur of ``sigma`` px; one of 6 px or more on an image of 6 ``sigma`` or
    more a side computed on ``img`` reduced by a third of ``sigma`` (area averaging, the
    reduction's own spread taken off the blur) and enlarged back, so that its cost does
    not grow with ``sigma``: within 0.1 % of the full blur at the median pixel, 2 % at
    the worst inside, more within 2 ``sigma`` of the border (hence not on smaller
    images, which are cheap to blur in full)."""
    k = int(sigma // 3)
    hh, ww = img.shape[:2]
    if k < 2 or min(hh, ww) < 6 * sigma:
        return cv2.GaussianBlur(img, (0, 0), sigma)
    small = cv2.resize(img, (max(1, ww // k), max(1, hh // k)), interpolation=cv2.INTER_AREA)
    blurred = cv2.GaussianBlur(small, (0, 0), float(np.sqrt(max(sigma * sigma - k * k / 4.0, 0.25))) / k)
    return cv2.resize(blurred, (ww, hh), interpolation=cv2.INTER_LINEAR)


def ref_coords(mx: NDArray[np.float32], my: NDArray[np.float32],
               pts: NDArray[np.floating]) -> NDArray[np.float32]:
    """Reference coordinates at crop points ``pts`` (N, 2) from the per-pixel maps."""
    x, y = pts[:, 0:1].astype(np.float32), pts[:, 1:2].astype(np.float32)
    return np.column_stack([cv2.remap(mx, x, y, cv2.INTER_LINEAR).ravel(),
                            cv2.remap(my, x, y, cv2.INTER_LINEAR).ravel()])
