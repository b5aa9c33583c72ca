"""Keypoints and matching: RootSIFT with a FLANN k-d tree and Lowe's ratio test; ORB
for whole-frame searches, screened by hashing, then matched by exact Hamming distances."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["Features", "detect", "match", "ReferenceIndex", "OrbIndex", "bit_signs", "detect_orb",
           "two_nearest"]


@dataclass(frozen=True)
class Features:
    """Keypoint positions (N, 2) in the detected image's pixels and descriptors (N, 128)."""

    points: NDArray[np.float64]
    descriptors: NDArray[np.float32] = field(repr=False)

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: NDArray[np.bool_]) -> Features:
        """The features where ``keep`` is True."""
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
    """Matches of ``query`` in the index of ``flann`` (``n_train`` features) that pass the
    ratio test, each train feature taken once (its nearest query); returns the query and
    train indices."""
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


_LSH = {"algorithm": 6, "table_number": 8, "key_size": 16, "multi_probe_level": 1}
"""FLANN's LSH index (algorithm 6): eight hash tables of 16-bit keys, each query also
probing the buckets one bit away (docs/decisions.md: what fewer probes or shorter keys
missed)."""


class OrbIndex:
    """A reference's ORB features for whole-frame searches: screened by hashing
    (:meth:`screen`), matched by exact brute-force Hamming distances, computed as one
    matrix product (:func:`two_nearest`)."""

    def __init__(self, points: NDArray[np.float64], descriptors: NDArray[np.uint8]):
        self.points, self.descriptors = points, descriptors
        self._signs_t = np.ascontiguousarray(bit_signs(descriptors).T)
        self._lsh = cv2.flann.Index(descriptors, _LSH) if len(descriptors) >= 2 else None

    def screen(self, descriptors: NDArray[np.uint8],
               ratio: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Like :meth:`match` by locality-sensitive hashing (FLANN's LSH index): each query
        compared with the few reference descriptors that share a hash bucket with it, not
        all.  Approximate (some nearest ones are missed, and a far second nearest, so the
        ratio test passes more), at a fifth of the cost: it tells whether a reference may
        be in view."""
        empty = np.zeros(0, np.intp)
        if len(descriptors) < 2 or self._lsh is None:
            return empty, empty
        idx, dist = self._lsh.knnSearch(descriptors, 2, params={})
        found = (idx[:, 1] >= 0) & (dist[:, 0] < ratio * dist[:, 1].astype(np.float64))
        query = np.nonzero(found)[0]
        train, at = np.unique(idx[query, 0], return_index=True)
        return query[at], train.astype(np.intp)

    def match(self, signs: NDArray[np.float32], ratio: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Indices (query, reference) of ratio-test matches of a frame's descriptors, given
        as :func:`bit_signs` (computed once per frame for all references), one per
        reference point (its first query)."""
        empty = np.zeros(0, np.intp)
        if len(signs) < 2 or len(self.descriptors) < 2:
            return empty, empty
        best, first, second = two_nearest(signs, self._signs_t)
        query = np.nonzero(first < ratio * second)[0]
        train, at = np.unique(best[query], return_index=True)
        return query[at], train


def bit_signs(desc: NDArray[np.uint8]) -> NDArray[np.float32]:
    """Binary descriptors (N, B bytes) as (N, 8 B) vectors of +1 (bit set) and -1."""
    return np.unpackbits(desc, axis=1).astype(np.float32) * 2 - 1


def two_nearest(query: NDArray[np.float32], train_t: NDArray[np.float32],
                rows: int = 1024) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """The nearest train descriptor of each query by Hamming distance and the distances
    to the nearest and the second nearest, the descriptors given as +-1 vectors
    (:func:`bit_signs`; ``train_t`` transposed, (bits, M)).  Their product is bits - 2 x
    Hamming distance, exact in float32, so this gives what OpenCV's brute-force matcher
    gives, faster (a matrix product, by BLAS)."""
    bits = train_t.shape[0]
    best = np.empty(len(query), np.intp)
    top = np.empty((len(query), 2), np.float64)
    for r0 in range(0, len(query), rows):
        agree = query[r0:r0 + rows] @ train_t
        j = np.argmax(agree, axis=1)
        at = np.arange(len(j))
        top[r0:r0 + len(j), 0] = agree[at, j]
        agree[at, j] = -np.inf
        top[r0:r0 + len(j), 1] = agree.max(axis=1)
        best[r0:r0 + len(j)] = j
    dist = (bits - top) / 2
    return best, dist[:, 0], dist[:, 1]
