"""Block matching of a picture partly hidden by something in front."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.tracking.blocks import agreeing, block_shifts


def _texture(w: int, h: int, seed: int = 3) -> np.ndarray:
    noise = np.random.default_rng(seed).uniform(0, 255, (h, w)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 3.0) * 4 - 384, 0, 255).astype(np.uint8)


def _frame(shift: tuple[float, float], hidden_from: int) -> tuple[np.ndarray, np.ndarray]:
    """A 400x300 frame holding a 200x160 texture at (100, 70) moved by ``shift`` (px), the
    frame's columns from ``hidden_from`` on covered by a smooth shade (someone in front);
    and the texture where it was expected (unmoved)."""
    picture = _texture(200, 160)
    frame = np.full((300, 400), 120, np.uint8)
    frame[70:230, 100:300] = picture
    move = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    frame = cv2.warpAffine(frame, move, (400, 300), flags=cv2.INTER_CUBIC, borderValue=(120,))
    shade = np.tile(np.linspace(70, 110, 400 - hidden_from), (300, 1)).astype(np.uint8)
    frame[:, hidden_from:] = shade
    return frame, picture


def test_the_blocks_left_in_view_agree_on_the_shift():
    """The texture moved 3.4 px right and 2.2 px up, its right 60 % hidden: the blocks in
    view find the shift to a tenth of a pixel, and no hidden block agrees with them."""
    frame, picture = _frame((3.4, -2.2), hidden_from=180)
    inside = np.full(picture.shape, 255, np.uint8)
    shifts = block_shifts(picture, inside, frame, (100, 70), block=24, reach=24, min_texture=6.0)
    agree, moved = agreeing(shifts, min_score=0.75, tolerance=2.0, min_similar=12)
    assert agree.sum() >= 12
    np.testing.assert_allclose(shifts[agree, 2:4].mean(axis=0), [3.4, -2.2], atol=0.1)
    # the similarity fitted to them: the same shift, no turn, no change of size
    np.testing.assert_allclose(moved[:, :2], np.eye(2), atol=0.01)
    centre = np.array([150.0, 150.0])
    np.testing.assert_allclose(moved[:, :2] @ centre + moved[:, 2] - centre, [3.4, -2.2], atol=0.15)
    assert (shifts[agree, 0] + 12 < 180).all()  # every agreeing block wholly in view
    # blocks are matched only where the frame holds their whole search window
    assert shifts[:, 0].min() >= 100 + 12 and shifts[:, 1].min() >= 70 + 12


@pytest.mark.parametrize("hidden_from", [0, 60])
def test_a_hidden_picture_has_no_blocks_that_agree(hidden_from):
    """Wholly hidden, or with no block of it in view, the picture's blocks match the shade
    and the frame around it at scattered places: too few agree to count."""
    frame, picture = _frame((3.4, -2.2), hidden_from=hidden_from)
    inside = np.full(picture.shape, 255, np.uint8)
    shifts = block_shifts(picture, inside, frame, (100, 70), block=24, reach=24, min_texture=6.0)
    assert agreeing(shifts, min_score=0.75, tolerance=2.0, min_similar=12)[0].sum() < 5


def test_blocks_outside_the_mask_or_without_texture_are_not_matched():
    frame, picture = _frame((0.0, 0.0), hidden_from=400)
    inside = np.full(picture.shape, 255, np.uint8)
    inside[:, 100:] = 0
    flat = picture.copy()
    flat[:80] = 128
    shifts = block_shifts(flat, inside, frame, (100, 70), block=24, reach=24, min_texture=6.0)
    assert len(shifts) and (shifts[:, 0] + 12 <= 100 + 100).all()  # wholly inside the mask
    assert (shifts[:, 1] + 12 > 70 + 80).all()  # some of each block below the flat rows
    whole = shifts[:, 1] - 12 >= 70 + 80  # the blocks wholly in the textured rows
    assert agreeing(shifts, 0.75, 2.0, 12)[0][whole].all()
    # each block's sub-pixel peak is a little off where the frame beyond the block differs
    # (here 0.35 px at the picture's edge); their mean is not
    np.testing.assert_allclose(shifts[whole, 2:4], 0.0, atol=0.5)
    np.testing.assert_allclose(shifts[whole, 2:4].mean(axis=0), 0.0, atol=0.05)


def test_blocks_of_a_picture_expected_too_large_agree_on_its_size():
    """Expected 8 % too large (a homography followed on too few points), the blocks' shifts
    grow across the picture: no one shift holds them, a similarity does, and gives the
    size back.  With fewer blocks than ``min_similar`` only those that share a shift
    agree."""
    picture = _texture(200, 160)
    frame = np.full((300, 400), 120, np.uint8)
    frame[70:230, 100:300] = picture
    big = cv2.resize(picture, (216, 173), interpolation=cv2.INTER_CUBIC)  # 1.08 x, about its centre
    inside = np.full(big.shape, 255, np.uint8)
    shifts = block_shifts(big, inside, frame, (92, 64), block=24, reach=24, min_texture=6.0)
    agree, moved = agreeing(shifts, 0.75, 2.0, min_similar=12)
    assert agree.mean() > 0.8
    scale = np.sqrt(abs(np.linalg.det(moved[:, :2])))
    assert abs(scale - 1 / 1.08) < 0.01
    few, shift_only = agreeing(shifts, 0.75, 2.0, min_similar=len(shifts) + 1)
    assert few.sum() < agree.sum() and np.allclose(shift_only[:, :2], np.eye(2))
