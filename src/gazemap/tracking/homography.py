"""Homography estimation (USAC MAGSAC) and validation.

A failed estimate is a value, not an exception: :class:`Estimate` with ``ok`` False
carries the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import apply, box_corners, edge_turns, image_corners

__all__ = ["Estimate", "estimate", "plausible"]

Array = NDArray[np.floating]  # float32 or float64


@dataclass(frozen=True)
class Estimate:
    """A homography estimated from matches (``h``, None where none), its inliers and matches,
    and why it was rejected (``reason``; empty where it holds)."""
    h: Array | None
    inliers: int
    matches: int
    reason: str = ""

    @property
    def ok(self) -> bool:
        """Whether the estimate holds: a homography that passed every check."""
        return self.h is not None and not self.reason

    def __bool__(self) -> bool:
        return self.ok


def estimate(src: Array, dst: Array, threshold: float, min_inliers: int,
             min_ratio: float) -> tuple[Estimate, NDArray[np.bool_]]:
    """``dst_from_src`` by MAGSAC, and the inlier mask."""
    n = len(src)
    none = np.zeros(n, bool)
    if n < max(4, min_inliers):
        return Estimate(None, 0, n, "too few matches"), none
    h, mask = cv2.findHomography(src.astype(np.float32), dst.astype(np.float32), cv2.USAC_MAGSAC,
                                 threshold, maxIters=2000, confidence=0.999)
    if h is None or mask is None:
        return Estimate(None, 0, n, "no homography"), none
    inl = mask.ravel().astype(bool)
    k = int(inl.sum())
    if k < min_inliers:
        return Estimate(None, k, n, "too few inliers"), inl
    if k < min_ratio * n:
        return Estimate(None, k, n, "inlier ratio too low"), inl
    if not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-12:
        return Estimate(None, k, n, "degenerate"), inl
    return Estimate(h / h[2, 2], k, n), inl


_BEYOND_VIEW = ("reference straddles the horizon", "corners at infinity", "view too oblique")
"""What a large reference seen from near may show only beyond the view: its far corners
behind the camera's image plane, or foreshortened by a wide angle."""


def plausible(frame_from_ref: Array, ref_size: tuple[int, int], frame_width: float,
              min_scale: float, max_anisotropy: float, corners: Array | None = None,
              seen: Array | None = None) -> str:
    """Why the reference's projected outline cannot be a view of a plane ('' if it can):
    not convex or mirrored, the plane behind the camera, too small, or too oblique.

    ``corners`` (4, 2; TL TR BR BL, reference px) replace the image's corners where only
    part of the reference is meant (a keyframe's region of interest).  ``seen`` (N, 2):
    the reference points the homography rests on (its inliers); where the whole outline
    fails by what may lie beyond the view (a picture filling the view from a step away
    has its far corners behind the camera's image plane, or foreshortened by a wide
    angle), the box of the reference those points span is judged instead."""
    box = image_corners(ref_size) if corners is None else np.asarray(corners, np.float64).reshape(4, 2)
    why = _outline_reason(frame_from_ref, box, frame_width, min_scale, max_anisotropy)
    if why not in _BEYOND_VIEW or seen is None or len(seen) < 4:
        return why
    lo = np.maximum(np.min(seen, axis=0), box.min(axis=0))
    hi = np.minimum(np.max(seen, axis=0), box.max(axis=0))
    if np.any(hi <= lo):
        return why
    return _outline_reason(frame_from_ref, box_corners(lo[0], lo[1], hi[0], hi[1]), frame_width,
                           min_scale, max_anisotropy)


def _outline_reason(frame_from_ref: Array, box: Array, frame_width: float, min_scale: float,
                    max_anisotropy: float) -> str:
    """:func:`plausible`'s verdict on one outline ``box`` (4, 2) of reference pixels."""
    hom = np.column_stack([box, np.ones(4)]) @ frame_from_ref.T
    if np.any(hom[:, 2] <= 0) != np.all(hom[:, 2] <= 0):
        return "reference straddles the horizon"
    c = apply(frame_from_ref, box)
    if not np.all(np.isfinite(c)):
        return "corners at infinity"
    edges = np.roll(c, -1, axis=0) - c
    cross = edge_turns(c)
    if not (np.all(cross > 0) or np.all(cross < 0)):
        return "outline not convex"
    if np.all(cross < 0):
        return "outline mirrored"
    sides = np.linalg.norm(edges, axis=1)
    if sides.min() < min_scale * frame_width:
        return "outline too small"
    ratios = (sides[0] / sides[2], sides[2] / sides[0], sides[1] / sides[3], sides[3] / sides[1])
    if max(ratios) > max_anisotropy:
        return "view too oblique"
    return ""
