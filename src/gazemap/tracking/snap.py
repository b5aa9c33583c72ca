"""A tracked frame's homography re-estimated against the reference itself, warped in by
the tracked homography: densely where that holds (:func:`snap_dense`), else by its
tracked points (:func:`snap_points`).  Anchored on the reference in every frame, not
only at registrations, so tracking errors do not add up between them."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .align import view_pairs
from .pixels import flattened, match_levels, reduction, ref_coords
from .points import fit_points, flow_from_reference, seed_confirmed
from .prepared import PreparedReference
from .state import Array, Context, RefState
from .view import Warped, warp_points, warp_reduced

__all__ = ["snap_tracked", "snap_points", "snap_dense", "snap_anchor"]


def snap_tracked(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> None:
    """Align a tracked frame to the reference itself: densely where that holds
    (:func:`snap_dense`, with ``snap_dense``, on a view of at most ``dense_max_px``
    pixels), else by its tracked points (:func:`snap_points`, on that view where it was
    not reduced, else at full resolution around the points); both from the reference
    warped in by the tracked homography, which a failed dense alignment leaves as it
    was.  After ``dense_patience`` failed dense alignments in a row, the next
    ``dense_rest_frames`` frames go to the points straight away."""
    assert s.ref_from_undistorted is not None
    cfg = ctx.cfg
    if cfg.snap_dense and s.dense_rest > 0:
        s.dense_rest -= 1
    elif cfg.snap_dense:
        small = warp_reduced(ctx, ref, s.ref_from_undistorted, gray, cfg.dense_max_px)
        if small is None:
            return
        if snap_dense(ctx, ref, s, *small):
            s.dense_misses = 0
            return
        s.dense_misses += 1
        if s.dense_misses >= cfg.dense_patience:
            s.dense_rest = cfg.dense_rest_frames
        if small[1] is None:
            snap_points(ctx, ref, s, gray, small[0])
            return
    snap_points(ctx, ref, s, gray)


def snap_points(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                view: Warped | None = None) -> None:
    """Re-estimate a tracked frame's homography from its tracked points aligned to the
    reference itself, warped into the frame by the tracked homography (one Lucas-Kanade
    level, both images high-passed so that shading across the picture does not pull
    the points; the frame fills the warped image around the picture, so that windows
    at its border compare like with like).  The points themselves are followed on as
    before.  Anchored on the reference in every frame, not only at registrations, so
    that tracking's error does not grow between them.  Frames filled in backwards
    (:func:`backfill`, smeared by motion) are not snapped.  ``view``: the reference
    warped into the frame by ``s.ref_from_undistorted`` (:func:`warp_reference`), else
    warped at full resolution where the points can see it (:func:`warp_points`: squares
    as wide as the Lucas-Kanade window, the high pass's reach and a margin)."""
    cfg = ctx.cfg
    assert s.ref_from_undistorted is not None
    offsets = None
    if view is None:
        if not len(s.raw):
            return
        half = cfg.lk_window // 2 + int(np.ceil(3 * cfg.snap_highpass_px)) + 2
        pts = s.raw.reshape(-1, 2).astype(np.float64)
        got = warp_points(ctx, ref, s.ref_from_undistorted, gray, pts, half)
        if got is None:
            return
        view, offsets = got
    flow = flow_from_reference(ctx, ref, s, gray, levels=0, fill=True,
                               highpass=cfg.snap_highpass_px, view=view, offsets=offsets)
    if flow is None:
        return
    hh, ww = flow.inside.shape
    in_crop = (flow.start >= 0).all(axis=1) & (flow.start < [ww - 1, hh - 1]).all(axis=1)
    use = flow.held & in_crop
    q = np.round(flow.start[use]).astype(int)
    use[use] = flow.inside[q[:, 1], q[:, 0]] > 0
    if use.sum() < cfg.min_inliers:
        return
    ref_xy = ref_coords(flow.mx, flow.my, flow.start[use])
    est, _ = fit_points(ctx, ref, flow.end[use] + flow.origin[use], ref_xy, cfg.min_tracked)
    if est:
        s.ref_from_undistorted = est.h


def snap_dense(ctx: Context, ref: PreparedReference, s: RefState, view: Warped,
               small_from_crop: Array | None = None) -> bool:
    """Align the reference densely (ECC) from where tracking put it, both images
    divided by their blur of ``snap_dense_flatten_px`` (vignetting's shading out), and
    take the homography of that alignment (the tracked points are followed on as
    before); False where it fails, ``s.ref_from_undistorted`` then as it was.  ``view``:
    the reference warped into the frame by ``s.ref_from_undistorted``
    (:func:`warp_reduced`), reduced by ``small_from_crop`` where that is given."""
    crop, inside = view.crop, view.inside
    # the frame fills the warped image around the picture, so that the blur divided
    # out near its outline is the frame's there too
    filled = np.where(inside > 0, match_levels(view.image, crop, inside > 0), crop)
    scale = reduction(small_from_crop)
    sigma = ctx.cfg.snap_dense_flatten_px * scale
    pairs = view_pairs(ctx, view, small_from_crop, flattened(filled, sigma), flattened(crop, sigma),
                       ctx.cfg.snap_dense_iterations, inverse=True)
    if pairs is None:
        return False
    est, _ = fit_points(ctx, ref, *pairs, ctx.cfg.min_inliers)
    if est:
        s.ref_from_undistorted = est.h
    return bool(est)


def snap_anchor(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> bool:
    """An anchor frame of a reference that tracking still holds, aligned to the reference
    as a tracked frame is snapped (:func:`snap_dense`), and its points seeded afresh from
    that alignment (those the warped reference confirms, :func:`seed_confirmed`), which
    they are followed from on; False, the state as it was, where the dense alignment
    fails or fewer than ``min_tracked`` points hold (the anchor is then aligned by its
    corners).  The tracked frame's start is within a pixel or two, as the snap's is, so
    the snap's alignment does what the corners' alignment and its dense polish do, at
    half their cost (docs/decisions.md)."""
    assert s.ref_from_undistorted is not None
    before, origin, coasted = s.saved(), s.origin, s.coasted
    small = warp_reduced(ctx, ref, s.ref_from_undistorted, gray, ctx.cfg.dense_max_px)
    if small is not None and snap_dense(ctx, ref, s, *small):
        seed_confirmed(ctx, ref, s, gray)
        if len(s.raw) >= ctx.cfg.min_tracked:
            s.since_anchor = 0
            s.origin, s.origin_gray = s.raw.copy(), gray
            return True
    s.restore(before)
    s.origin, s.coasted = origin, coasted
    return False
