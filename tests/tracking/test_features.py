"""Keypoint matching: the whole-frame ORB match is exact brute-force Hamming matching, its
screen by hashing finds most of its matches."""

import cv2
import numpy as np

from gazemap.tracking.features import OrbIndex, bit_signs, detect_orb, two_nearest


def test_two_nearest_gives_the_hamming_distances_of_flipped_bits():
    rng = np.random.default_rng(3)
    train = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    picks = rng.choice(300, 50, replace=False)
    flips = rng.integers(0, 40, 50)
    query = train[picks].copy()
    for row, n in enumerate(flips):
        bits = np.unpackbits(query[row])
        bits[rng.choice(256, n, replace=False)] ^= 1
        query[row] = np.packbits(bits)
    full = np.unpackbits(query[:, None, :] ^ train[None, :, :], axis=2).sum(axis=2)
    second = np.sort(full, axis=1)[:, 1]
    best, d0, d1 = two_nearest(bit_signs(query), np.ascontiguousarray(bit_signs(train).T), rows=16)
    # random descriptors are ~128 bits apart: a copy with < 40 flipped bits is the nearest
    np.testing.assert_array_equal(best, picks)
    np.testing.assert_array_equal(d0, flips)
    np.testing.assert_array_equal(d1, second)


def _textured(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 256, (60, 80), dtype=np.uint8), (640, 480),
                     interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def test_the_orb_match_gives_what_opencvs_brute_force_matcher_gives():
    ref = _textured(1)
    view = cv2.warpAffine(ref, cv2.getRotationMatrix2D((320, 240), 12, 0.8), (640, 480))
    view = np.hstack([view, _textured(2)[:, :320]])  # a part that matches nothing
    ref_pts, ref_desc = detect_orb(ref, 1500)
    _, desc = detect_orb(view, 2000)
    index = OrbIndex(ref_pts, ref_desc)
    q, t = index.match(bit_signs(desc), 0.8)
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(desc, ref_desc, k=2)
    pairs = np.array([(m[0].queryIdx, m[0].trainIdx) for m in knn if m[0].distance < 0.8 * m[1].distance])
    _, first = np.unique(pairs[:, 1], return_index=True)
    assert len(q) > 100
    np.testing.assert_array_equal(q, pairs[first, 0])
    np.testing.assert_array_equal(t, pairs[first, 1])


def test_the_hashed_screen_finds_most_exact_matches_and_little_in_what_does_not_match():
    """The screen compares each query with the reference descriptors sharing a hash bucket:
    most matches of the exact match among its own, and from a picture that is not the
    reference too few to register."""
    ref = _textured(1)
    view = cv2.warpAffine(ref, cv2.getRotationMatrix2D((320, 240), 12, 0.8), (640, 480))
    ref_pts, ref_desc = detect_orb(ref, 1500)
    _, desc = detect_orb(view, 2000)
    index = OrbIndex(ref_pts, ref_desc)
    exact = set(zip(*index.match(bit_signs(desc), 0.8), strict=True))
    q, t = index.screen(desc, 0.8)
    assert len(exact) > 100 and len(exact & set(zip(q, t, strict=True))) >= 0.7 * len(exact)
    assert len(np.unique(t)) == len(t)  # each reference descriptor taken once
    pts, other = detect_orb(_textured(4), 2000)
    q, t = index.screen(other, 0.8)
    h, inliers = cv2.findHomography(pts[q], ref_pts[t], cv2.USAC_MAGSAC, 3.0)
    assert h is None or inliers.sum() < 14
