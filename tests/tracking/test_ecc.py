from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.tracking.ecc import ecc_homography


def _texture(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.5)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def _corners_apart(a: np.ndarray, b: np.ndarray, w: int, h: int) -> float:
    pts = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64).reshape(-1, 1, 2)
    return float(np.abs(cv2.perspectiveTransform(pts, a) - cv2.perspectiveTransform(pts, b)).max())


TRUE = np.array([[1.01, 0.012, 1.6], [-0.008, 0.995, -1.1], [2e-5, -1.5e-5, 1.0]])


def test_recovers_a_known_homography_to_a_hundredth_of_a_pixel():
    image = _texture()
    h, w = image.shape
    # template(x) = image(TRUE x): the answer is TRUE
    # sampled as the alignment samples (bilinear): OpenCV's is 0.03 px off on this one
    template = cv2.warpPerspective(image, TRUE, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    mask = np.zeros((h, w), np.uint8)
    mask[10:-10, 10:-10] = 255
    rho, found = ecc_homography(template, image, mask, np.eye(3), 50, eps=1e-9)
    assert rho > 0.999
    assert _corners_apart(found, TRUE, w, h) < 0.01


def test_gain_and_offset_between_the_images_do_not_move_it():
    image = _texture(seed=1)
    h, w = image.shape
    template = cv2.warpPerspective(image, TRUE, (w, h), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
    mask = np.zeros((h, w), np.uint8)
    mask[10:-10, 10:-10] = 255
    _, plain = ecc_homography(template, image, mask, np.eye(3), 50, eps=1e-9)
    _, scaled = ecc_homography(template, 0.4 * image + 60, mask, np.eye(3), 50, eps=1e-9)
    assert _corners_apart(plain, scaled, w, h) < 1e-3


def test_agrees_with_opencv_on_a_soft_camera_image_of_a_sharp_template():
    sharp = _texture(seed=2)
    h, w = sharp.shape
    # soft(TRUE x) = sharp(x), blurred and noisy: the answer is TRUE
    soft = cv2.GaussianBlur(cv2.warpPerspective(sharp, TRUE, (w, h), flags=cv2.INTER_CUBIC),
                            (0, 0), 1.5)
    soft += np.random.default_rng(3).normal(0, 2, soft.shape).astype(np.float32)
    mask = np.zeros((h, w), np.uint8)
    mask[20:-20, 20:-20] = 255
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-8)
    _, theirs = cv2.findTransformECC(sharp, soft, np.eye(3, dtype=np.float32), cv2.MOTION_HOMOGRAPHY,
                                     crit, mask, 5)
    _, ours = ecc_homography(sharp, soft, mask, np.eye(3), 100, eps=1e-8)
    assert _corners_apart(ours, TRUE, w, h) < 0.1
    assert _corners_apart(ours, theirs.astype(np.float64), w, h) < 0.1


@pytest.mark.parametrize("case", ["flat template", "tiny mask", "inverted image"])
def test_fails_where_nothing_pins_a_homography_down(case):
    image = _texture(seed=4)
    h, w = image.shape
    mask = np.full((h, w), 255, np.uint8)
    template = image.copy()
    if case == "flat template":
        template[:] = 128
    elif case == "tiny mask":
        mask[:] = 0
        mask[:5, :5] = 255
    else:
        image = 255 - image
    assert ecc_homography(template, image, mask, np.eye(3), 20) is None
