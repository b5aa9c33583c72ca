"""A reference prepared once for the default method: its keypoints' indexes, outline and
image pyramid."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..references import Reference
from .config import TrackerConfig
from .features import OrbIndex, ReferenceIndex, detect, detect_orb

__all__ = ["PreparedReference", "prepare_reference"]

Array = NDArray[np.floating]


@dataclass
class PreparedReference:
    """A reference made ready once for every frame: its SIFT and ORB indexes, the outline and
    corners of the part that matters, and its pyramid."""
    reference: Reference
    index: ReferenceIndex
    orb: OrbIndex
    outline: Array
    """(K, 2) points along the region's border, reference px."""
    pyramid: list[NDArray[np.uint8]]
    """The grey reference at halving resolutions."""
    region: Array
    """(4, 2) corners TL TR BR BL of the part that matters: the mask's box."""


def prepare_reference(ref: Reference, config: TrackerConfig) -> PreparedReference:
    """Features of a reference, computed once (reduced when it is very large).  OpenCV's
    random state is seeded before each randomized index is built, so that each is the
    same in every run, whatever was built before it."""
    gray = ref.gray
    scale = min(1.0, config.reference_max_side / max(gray.shape))
    feats = detect(gray, config.reference_features, ref.mask, scale, config.sift_contrast)
    cv2.setRNGSeed(0)
    index = ReferenceIndex(feats)
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else gray
    mask = None
    if ref.mask is not None:
        mask = cv2.resize(ref.mask, small.shape[::-1], interpolation=cv2.INTER_NEAREST)
    orb_pts, orb_desc = detect_orb(small, config.orb_reference_features, mask)
    cv2.setRNGSeed(0)
    orb = OrbIndex((orb_pts + 0.5) / scale - 0.5, orb_desc)
    region = ref.region
    (x0, y0), (x1, _), (_, y1) = region[0], region[1], region[2]
    t = np.linspace(0, 1, 9)[:-1]
    top = np.column_stack([x0 + t * (x1 - x0), np.full(8, y0)])
    right = np.column_stack([np.full(8, x1), y0 + t * (y1 - y0)])
    bottom = np.column_stack([x1 - t * (x1 - x0), np.full(8, y1)])
    left = np.column_stack([np.full(8, x0), y1 - t * (y1 - y0)])
    pyramid = [gray]
    while min(pyramid[-1].shape) >= 32 and len(pyramid) < 6:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    return PreparedReference(ref, index, orb, np.vstack([top, right, bottom, left]),
                             pyramid, region)
