"""Following a reference by the blocks of it left in view (:func:`coast`): for a small
picture half hidden by people while the view turns, whose tracked points die in the
smear and whose hidden part spoils every alignment of the whole picture."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .blocks import agreeing, block_shifts
from .homography import Estimate
from .motion import smear_along, translation
from .pixels import match_levels, ref_coords
from .prepared import PreparedReference
from .state import Array, Context, RefState
from .view import moved_by, validated, warp_reference

__all__ = ["BlocksMove", "coast", "blocks_moved"]


class BlocksMove(NamedTuple):
    """Where the agreeing blocks moved a reference (:func:`blocks_moved`)."""

    ref_from_undistorted: Array
    frame_xy: Array
    """The agreeing blocks' places in the frame (raw px)."""
    ref_xy: Array
    """Their reference coordinates."""
    share: float
    """The share of the view's motion the reference was smeared by."""
    change: float
    """How far the move carried the blocks (the largest, raw px)."""


def coast(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8], tracked: Array | None,
          last: Array, motion: Array) -> bool:
    """Follow the reference by the blocks of it left in view (:func:`blocks_moved`),
    from where the ``tracked`` points put it or else from its ``last`` place (the
    neighbouring frame's) moved by ``motion`` (px, a vector: the view's, from there to
    here), again from each result (``coast_passes`` in all) until the blocks move it
    less than ``coast_settled_px``; their last places become its tracked points.  For
    a small picture half hidden by people while the view turns, whose tracked points
    die in the smear and whose hidden part spoils every alignment of the whole picture.
    Where it does not settle the state is left as it was."""
    cfg = ctx.cfg
    h = tracked if tracked is not None else moved_by(ctx, ref, last, translation(motion))
    if s.coasted >= cfg.coast_max_frames or h is None:
        return False
    shares = cfg.blur_shares
    for _ in range(cfg.coast_passes):
        moved = blocks_moved(ctx, ref, gray, h, motion, shares)
        if moved is None:
            return False
        h, frame_xy, ref_xy, share, change = moved
        shares = (share,)
        if change < cfg.coast_settled_px * ctx.px:
            break
    else:
        return False
    s.ref_from_undistorted = h
    s.raw = frame_xy.astype(np.float32).reshape(-1, 1, 2)
    s.ref = ref_xy
    s.velocity = np.zeros_like(s.raw)
    s.origin, s.origin_gray = s.raw.copy(), gray
    s.coasted += 1
    return True


def blocks_moved(ctx: Context, ref: PreparedReference, gray: NDArray[np.uint8], h: Array, motion: Array,
                 shares: tuple[float, ...]) -> tuple[Array, Array, Array, float, float] | None:
    """The reference warped into the frame by ``h`` and smeared along each of ``shares``
    of its ``motion`` between frames (px, a vector) in turn, each of its blocks is looked
    for around its place (:func:`~gazemap.tracking.blocks.block_shifts`); where enough
    agree on one move (:func:`~gazemap.tracking.blocks.agreeing`: a similarity, a shift
    where few hold), that move carries it.  Returns the moved ``ref_from_undistorted``,
    the agreeing blocks' places in the frame and their reference coordinates, the share
    that held and how far the map moved them (the largest move of an agreeing block,
    px); None where too few agree."""
    cfg = ctx.cfg
    view = warp_reference(ctx, ref, h, gray)
    if view is None:
        return None
    (x0, y0), crop, warped, inside, mx, my = view
    reach = max(2, int(round(cfg.coast_reach_px * ctx.px)))
    block = max(8, int(round(cfg.coast_block_px * ctx.px)))
    for share in shares:
        smeared, mask = smear_along(warped, inside, motion * share, cfg.min_smear_px)
        if not mask.any():  # a small picture, eroded away by a long smear: no block to match
            continue
        smeared = match_levels(smeared, crop, mask > 0)
        shifts = block_shifts(smeared, mask, gray, (x0, y0), block, reach, cfg.coast_min_texture)
        agree, moved = agreeing(shifts, cfg.coast_min_score, cfg.coast_agree_px * ctx.px,
                                cfg.coast_affine_blocks)
        n = int(agree.sum())
        if n >= max(cfg.coast_min_blocks, cfg.coast_min_share * len(shifts)):
            break
    else:
        return None
    centre, shift = shifts[agree, :2], shifts[agree, 2:4]
    ref_xy = ref_coords(mx, my, centre - [x0, y0]).astype(np.float64)
    out = moved_by(ctx, ref, h, moved)
    if out is None or not validated(ctx, Estimate(out, n, n), ref, ref_xy):
        return None
    frame_xy = centre + shift
    change = float(np.linalg.norm(centre @ moved[:, :2].T + moved[:, 2] - centre, axis=1).max())
    return out, frame_xy, ref_xy, share, change
