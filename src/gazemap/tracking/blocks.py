"""Where the blocks of a warped picture lie in a frame: each block's best place by
normalized correlation, and the largest group of blocks that agree on one shift.

For a picture partly hidden by someone in front while the view turns: its tracked
points die in the smear and the hidden part spoils any alignment of the whole picture,
but the blocks left in view still find their places, and agree."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["block_shifts", "agreeing"]

Array = NDArray[np.floating]


def block_shifts(warped: NDArray[np.uint8], inside: NDArray[np.uint8], frame: NDArray[np.uint8],
                 origin: tuple[int, int], block: int, reach: int, min_texture: float) -> Array:
    """Best shift of each block of ``warped`` in ``frame``.

    ``warped`` (with its mask ``inside``) is a picture warped to where it is expected in
    ``frame``, its pixel (0, 0) at frame pixel ``origin``.  Blocks of ``block`` px, half
    overlapping, wholly inside the mask and with a spread of at least ``min_texture`` grey
    levels, are matched within ``reach`` px each way (normalized correlation, sub-pixel
    peak).  Returns (N, 5): each block's centre in the frame (x, y), its shift (dx, dy)
    and its correlation there (-1 where the best place is at the border of the search)."""
    x0, y0 = origin
    fh, fw = frame.shape
    hh, ww = warped.shape
    out = []
    for y in range(0, hh - block + 1, max(1, block // 2)):
        for x in range(0, ww - block + 1, max(1, block // 2)):
            if inside[y:y + block, x:x + block].min() == 0:
                continue
            tile = warped[y:y + block, x:x + block]
            if float(tile.std()) < min_texture:
                continue
            fx, fy = x0 + x - reach, y0 + y - reach
            if fx < 0 or fy < 0 or fx + block + 2 * reach > fw or fy + block + 2 * reach > fh:
                continue
            window = frame[fy:fy + block + 2 * reach, fx:fx + block + 2 * reach]
            score = cv2.matchTemplate(window, tile, cv2.TM_CCOEFF_NORMED)
            _, best, _, (bx, by) = cv2.minMaxLoc(score)
            if min(bx, by) == 0 or max(bx, by) == 2 * reach:
                best = -1.0  # at the border of the search: its place is further off
            dx = bx - reach + _peak_offset(score[by, max(bx - 1, 0):bx + 2], bx)
            dy = by - reach + _peak_offset(score[max(by - 1, 0):by + 2, bx], by)
            out.append((x0 + x + block / 2, y0 + y + block / 2, dx, dy, best))
    return np.array(out, np.float64).reshape(-1, 5)


def _peak_offset(row: NDArray[np.float32], at: int) -> float:
    """Sub-pixel offset of a correlation peak from three samples around it (a parabola);
    0 at the border of the search or where the samples do not curve down."""
    if at == 0 or len(row) < 3:
        return 0.0
    left, centre, right = (float(v) for v in row[:3])
    curve = left - 2.0 * centre + right
    return 0.5 * (left - right) / curve if curve < 0 else 0.0


def agreeing(shifts: Array, min_score: float, tolerance: float,
             min_similar: int) -> tuple[NDArray[np.bool_], Array]:
    """The largest group of blocks (rows of :func:`block_shifts`) that correlate by at
    least ``min_score`` and agree on one move of the picture within ``tolerance`` px, and
    that move (2 x 3, frame px).  With at least ``min_similar`` such blocks the move is a
    similarity (RANSAC over them: a picture's shift, and its size and turn where the
    expected place had them wrong), else a translation (the shift most blocks share)."""
    good = np.nonzero(shifts[:, 4] >= min_score)[0]
    out = np.zeros(len(shifts), bool)
    if len(good) >= min_similar:
        src = shifts[good, :2].astype(np.float32)
        fit, inl = cv2.estimateAffinePartial2D(src, src + shifts[good, 2:4].astype(np.float32),
                                               method=cv2.RANSAC, ransacReprojThreshold=tolerance)
        if fit is not None and int(inl.sum()) >= min_similar:
            out[good[inl.ravel() > 0]] = True
            return out, fit.astype(np.float64)
    if not len(good):
        return out, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    d = shifts[good, 2:4]
    near = np.hypot(d[:, None, 0] - d[None, :, 0], d[:, None, 1] - d[None, :, 1]) <= tolerance
    members = good[near[int(np.argmax(near.sum(axis=1)))]]
    out[members] = True
    shift = shifts[members, 2:4].mean(axis=0)
    return out, np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
