"""Keypoints and matching: RootSIFT with a FLANN k-d tree and Lowe's ratio test."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["Features", "detect", "match", "ReferenceIndex"]


@dataclass(frozen=True)
class Features:
    """Keypoint positions (N, 2) in the detected image's pixels and descriptors (N, 128)."""

    points: NDArray[np.float64]
    descriptors: NDArray[np.float32] = field(repr=False)

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: NDArray[np.bool_]) -> Features:
        return Features(self.points[keep], self.descriptors[keep])


def _rootsift(desc: NDArray[np.float32]) -> NDArray[np.float32]:
    """Hellinger-normalized SIFT (Arandjelović & Zisserman 2012): L1, then sqrt."""
    desc = desc / (np.abs(desc).sum(axis=1, keepdims=True) + 1e-7)
    return np.sqrt(desc).astype(np.float32)


def detect(gray: NDArray[np.uint8], n_features: int, mask: NDArray[np.uint8] | None,
           scale: float, contrast: float) -> Features:
    """RootSIFT features of ``gray``; ``scale`` < 1 detects on a reduced copy and reports
    positions in the original image's pixels.  ``contrast`` is SIFT's contrast threshold
    (``TrackerConfig.sift_contrast``)."""
    img, m = gray, mask
    if scale != 1.0:
        size = (max(8, int(round(gray.shape[1] * scale))), max(8, int(round(gray.shape[0] * scale))))
        img = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
        m = None if mask is None else cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
    sift = cv2.SIFT.create(nfeatures=n_features, contrastThreshold=contrast)
    kps, desc = sift.detectAndCompute(img, m)
    if desc is None or not kps:
        return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32))
    pts = np.array([k.pt for k in kps], np.float64)
    if scale != 1.0:
        pts = (pts + 0.5) / np.array([img.shape[1] / gray.shape[1], img.shape[0] / gray.shape[0]]) - 0.5
    return Features(pts, _rootsift(desc))


class ReferenceIndex:
    """A reference's features with a FLANN index built once."""

    def __init__(self, features: Features):
        self.features = features
        self._flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 48})
        if len(features):
            self._flann.add([features.descriptors])
            self._flann.train()

    def match(self, query: Features, ratio: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Indices (query, reference) of ratio-test matches, one per reference point."""
        return match(self._flann, query, len(self.features), ratio)


def match(flann: cv2.FlannBasedMatcher, query: Features, n_train: int,
          ratio: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    empty = np.zeros(0, np.intp)
    if len(query) < 2 or n_train < 2:
        return empty, empty
    knn = flann.knnMatch(query.descriptors, k=2)
    q, t, d = [], [], []
    for pair in knn:
        if len(pair) == 2 and pair[0].distance < ratio * pair[1].distance:
            q.append(pair[0].queryIdx)
            t.append(pair[0].trainIdx)
            d.append(pair[0].distance)
    if not q:
        return empty, empty
    qa, ta, da = np.array(q, np.intp), np.array(t, np.intp), np.array(d)
    order = np.argsort(da)
    _, first = np.unique(ta[order], return_index=True)  # keep the best match per ref point
    keep = order[first]
    return qa[keep], ta[keep]


def detect_orb(gray: NDArray[np.uint8], n_features: int,
               mask: NDArray[np.uint8] | None = None) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """ORB keypoints (N, 2) and binary descriptors (N, 32): a fast whole-frame search."""
    orb = cv2.ORB.create(nfeatures=n_features, scaleFactor=1.2, nlevels=8, fastThreshold=10)
    kps, desc = orb.detectAndCompute(gray, mask)
    if desc is None or not kps:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in kps], np.float64), desc


class OrbIndex:
    """A reference's ORB features for whole-frame searches (brute-force Hamming)."""

    def __init__(self, points: NDArray[np.float64], descriptors: NDArray[np.uint8]):
        self.points, self.descriptors = points, descriptors
        self._bf = cv2.BFMatcher(cv2.NORM_HAMMING)

    def match(self, desc: NDArray[np.uint8], ratio: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        empty = np.zeros(0, np.intp)
        if len(desc) < 2 or len(self.descriptors) < 2:
            return empty, empty
        knn = self._bf.knnMatch(desc, self.descriptors, k=2)
        pairs = [(m[0].queryIdx, m[0].trainIdx) for m in knn
                 if len(m) == 2 and m[0].distance < ratio * m[1].distance]
        if not pairs:
            return empty, empty
        arr = np.array(pairs, np.intp)
        _, first = np.unique(arr[:, 1], return_index=True)
        return arr[first, 0], arr[first, 1]
