"""Operations on image crops (gazemap.tracking.pixels): the wide blur on a reduced image,
and reduction to a bounded size."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.tracking.pixels import reduced, wide_blur, work_scale

from .scenes import smooth_texture


@pytest.mark.parametrize("sigma", [8.0, 12.0, 32.0])
def test_a_wide_blur_of_a_large_image_is_the_gaussian_blur_within_its_bounds(sigma):
    """On an image of 6 sigma a side or more the blur computed on a reduced copy is within
    0.1 % of OpenCV's full blur at the median pixel and 2 % at the worst pixel 2 sigma or
    more inside."""
    img = cv2.resize(smooth_texture(512), (400, 380)).astype(np.float32) + 20.0
    assert min(img.shape) >= 6 * sigma
    want = cv2.GaussianBlur(img, (0, 0), sigma)
    got = wide_blur(img, sigma)
    err = np.abs(got / want - 1.0)
    m = int(2 * sigma)
    assert got.shape == img.shape and got.dtype == np.float32
    assert np.median(err) < 0.001 and err[m:-m, m:-m].max() < 0.02


def test_a_narrow_blur_or_a_small_image_is_blurred_in_full():
    img = cv2.resize(smooth_texture(512), (150, 100)).astype(np.float32)
    np.testing.assert_array_equal(wide_blur(img, 32.0), cv2.GaussianBlur(img, (0, 0), 32.0))
    big = cv2.resize(smooth_texture(512), (400, 380)).astype(np.float32)
    np.testing.assert_array_equal(wide_blur(big, 5.0), cv2.GaussianBlur(big, (0, 0), 5.0))


def test_a_reduction_keeps_within_its_bound():
    """The reduced images hold at most the bound's pixels, whatever the rounding; images
    within it are left as they are."""
    small = np.full((363, 361), 255, np.uint8)
    assert reduced((small,), small, work_scale(small.shape, 131072)) == ((small,), None)
    for shape in [(1200, 1600), (1081, 1919), (400, 361)]:
        inside = np.full(shape, 255, np.uint8)
        scale = work_scale(shape, 131072)
        (img,), (mask, small_from_crop) = reduced((inside.copy(),), inside, scale)
        assert img.size <= 131072 and mask.shape == img.shape
        assert small_from_crop[0, 0] == pytest.approx(img.shape[1] / shape[1])
