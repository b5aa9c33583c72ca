"""Plane geometry every part of gazemap shares: points through homographies (one for
all, one each, or only those in front of the camera), inverses that tolerate a singular
matrix, the corners of boxes and images, and which way an outline turns.

Homographies are 3 x 3 arrays named by direction (``ref_from_undistorted`` takes
undistorted frame pixels to reference pixels); points are (N, 2) arrays; outlines are
(4, 2) corners in the order TL TR BR BL, or stacks of them (M, 4, 2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["apply", "apply_each", "apply_in_front", "inverse", "box_corners", "image_corners",
           "edge_turns", "convex", "convex_in_order"]

Array = NDArray[np.floating]  # float32 or float64


def apply(h: Array, pts: Array) -> Array:
    """Apply a 3x3 homography to points (N, 2)."""
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    hom = np.column_stack([pts, np.ones(len(pts))]) @ np.asarray(h).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return hom[:, :2] / hom[:, 2:3]


def apply_each(hs: Array, pts: Array) -> Array:
    """Apply per-point homographies (N, 3, 3) to points (N, 2)."""
    hom = np.einsum("nij,nj->ni", hs, np.column_stack([pts, np.ones(len(pts))]))
    with np.errstate(divide="ignore", invalid="ignore"):
        return hom[:, :2] / hom[:, 2:3]


def apply_in_front(h: Array, pts: Array) -> Array:
    """Points (N, 2) through a homography; NaN where they land behind (w <= 0)."""
    hom = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    return hom[:, :2] / np.where(hom[:, 2:3] > 1e-12, hom[:, 2:3], np.nan)


def inverse(hs: Array) -> Array:
    """Inverses of homographies (3, 3) or (M, 3, 3); NaN for a singular one (a degenerate
    estimate, or a table written by another tool), where ``np.linalg.inv`` raises for
    the whole stack."""
    hs = np.asarray(hs, np.float64)
    try:
        return np.linalg.inv(hs)
    except np.linalg.LinAlgError:
        if hs.ndim == 2:
            return np.full((3, 3), np.nan)
        return np.stack([inverse(h) for h in hs])


def box_corners(x0: float, y0: float, x1: float, y1: float) -> Array:
    """The corners (4, 2; TL TR BR BL) of the box from (x0, y0) to (x1, y1)."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)


def image_corners(size: tuple[int, int]) -> Array:
    """The outline (4, 2; TL TR BR BL) of a ``size`` = (W, H) image: its pixels' outer
    edges, pixel centres at integer coordinates."""
    w, h = size
    return box_corners(-0.5, -0.5, w - 0.5, h - 0.5)


def edge_turns(corners: Array) -> Array:
    """The cross product of each edge of outlines (..., 4, 2) with the next: all positive
    where the corners go TL TR BR BL in image coordinates (y down), all negative where
    mirrored, mixed where the outline is not convex."""
    edges = np.roll(corners, -1, axis=-2) - corners
    nxt = np.roll(edges, -1, axis=-2)
    with np.errstate(invalid="ignore"):
        return edges[..., 0] * nxt[..., 1] - edges[..., 1] * nxt[..., 0]


def convex(corners: Array) -> NDArray[np.bool_]:
    """Which outlines (..., 4, 2) are finite, convex and turn one way, as every view of a
    plane in front of the camera."""
    cross = edge_turns(corners)
    with np.errstate(invalid="ignore"):
        return np.asarray((cross > 0).all(axis=-1) | (cross < 0).all(axis=-1))


def convex_in_order(corners: Array) -> bool:
    """Whether one outline (4, 2) is convex with its corners in the order TL TR BR BL."""
    return bool(np.all(edge_turns(np.asarray(corners, np.float64)) > 0))
