"""The camera's turn between two frames, from the whole view.

A head-mounted camera's motion from one frame to the next is mostly a turn, and a turn
moves every point of the view by one homography of undistorted pixels, ``K R K^-1``,
whatever its depth.  Estimated from Lucas-Kanade on a grid over the whole frame (walls,
floor, other pictures, all of them), it holds in a smear that leaves a picture's own
points too few or too soft to fit a homography of eight parameters to.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..camera import CameraModel
from .config import TrackerConfig
from .flow import followed

Array = NDArray[np.floating]  # float32 or float64

__all__ = ["rotation_from_rays", "turn_between"]

# rotations fitted to pairs of rays; with half the points agreeing, a pair of agreeing
# points is among them with probability 1 - 0.75^100
_TRIES = 100


def rotation_from_rays(a: Array, b: Array) -> Array:
    """The rotation R that best takes unit rays ``a`` (..., N, 3) to ``b`` (b ~ R a;
    Kabsch), for each leading index alike."""
    u, _, vt = np.linalg.svd(np.swapaxes(b, -1, -2) @ a)
    u[..., :, 2] *= np.sign(np.linalg.det(u @ vt))[..., None]
    return u @ vt


def _robust_rotation(a: Array, b: Array, tol: float, tries: int, least: int) -> Array | None:
    """:func:`rotation_from_rays` over the rays that agree (within ``tol`` rad) with the
    best of ``tries`` rotations fitted to two rays each (RANSAC, a fixed random state so
    that results are repeatable); None where fewer than ``least`` agree."""
    rng = np.random.default_rng(0)
    pick = np.array([rng.choice(len(a), 2, replace=False) for _ in range(tries)])
    rs = rotation_from_rays(a[pick], b[pick])
    agree = np.linalg.norm(np.einsum("tij,nj->tni", rs, a) - b[None], axis=2) < tol
    best = agree[np.argmax(agree.sum(axis=1))]
    if best.sum() < least:
        return None
    return rotation_from_rays(a[best], b[best])


def turn_between(camera: CameraModel, p: Array, src: NDArray[np.uint8], dst: NDArray[np.uint8],
                 guess: Array, cfg: TrackerConfig, px: float = 1.0) -> Array | None:
    """The homography of undistorted pixels (camera matrix ``p``) from frame ``src`` to
    frame ``dst`` that a pure turn of the camera gives, or None where fewer than
    ``cfg.min_inliers`` points agree on one.  ``guess``: the view's motion from ``src``
    to ``dst`` (raw px, a vector).  The points: a grid every ``cfg.turn_grid_px`` (px@1280), followed
    by Lucas-Kanade as tracked points are (``lk_window``, ``lk_levels``, ``fb_max_px``),
    agreeing within ``cfg.turn_tol_px``; ``px``: the frame's width / 1280, which those
    two are given at."""
    h, w = src.shape[:2]
    spacing = cfg.turn_grid_px * px
    m = int(spacing)
    ys, xs = np.mgrid[m:h - m:spacing, m:w - m:spacing]
    grid = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32)
    moved, good = followed(src, dst, grid, grid + guess.astype(np.float32), cfg.lk_window,
                           cfg.lk_levels, cfg.fb_max_px)
    least = cfg.min_inliers
    if good.sum() < least:
        return None
    ra, rb = (camera.rays_from_raw(x.astype(np.float64)) for x in (grid[good], moved[good]))
    # in front of the camera, as points of the undistorted view are
    fin = np.isfinite(ra).all(axis=1) & np.isfinite(rb).all(axis=1) & (ra[:, 2] > 0) & (rb[:, 2] > 0)
    if fin.sum() < least:
        return None
    r = _robust_rotation(ra[fin], rb[fin], cfg.turn_tol_px * px / p[0, 0], _TRIES, least)
    if r is None:
        return None
    turn = p @ r @ np.linalg.inv(p)
    return turn / turn[2, 2]
