"""The reference itself aligned to a frame, from where a homography puts it: its corners
by Lucas-Kanade (:func:`refine`), densely by ECC (Evangelidis & Psarakis 2008) where the
corners do not pin it down or motion smeared the frame, and the whole picture pinned
down in a smear (:func:`aligned_smeared`)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import apply
from .ecc import ecc_homography
from .motion import smear_along
from .pixels import correlation, match_levels, reduced, reduction, ref_coords, work_scale
from .points import adopt, seed_confirmed
from .prepared import PreparedReference
from .state import Array, ChunkState, Context, RefState
from .view import Warped, outline_raw, warp_reduced, warp_reference

__all__ = ["refine", "refine_blurred", "align_in_place", "align_corners", "refine_reduced",
           "view_pairs", "ecc_pairs", "coarse_to_fine", "polish_dense", "aligned_smeared", "whole_aligned",
           "distinctness"]


def refine(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8], levels: int = 2,
           blur: Array | None = None, dense: bool = True, polish: bool = False) -> bool:
    """Align the reference, warped into the frame by ``s.ref_from_undistorted``, to the frame with
    Lucas-Kanade on its corners: sub-pixel correspondences over the whole picture.
    ``blur`` (px, a vector) smears the warped reference along a line first, as motion
    smears the frame, and aligns it densely instead (:func:`refine_reduced`).  On success
    ``s.ref_from_undistorted`` is re-estimated from the correspondences and they become
    the tracked points.  ``dense`` allows the dense fallback where the corners do not pin
    the reference down; ``polish`` follows a corner alignment with a dense one
    (:func:`polish_dense`)."""
    assert s.ref_from_undistorted is not None
    if blur is not None:
        return refine_reduced(ctx, ref, s, gray, blur)
    view = warp_reference(ctx, ref, s.ref_from_undistorted, gray)
    if view is None:
        return False
    (x0, y0), crop, warped, inside, mx, my = view
    warped = match_levels(warped, crop, inside > 0)
    if align_corners(ctx, ref, s, warped, crop, inside, mx, my, x0, y0, levels):
        if polish:
            polish_dense(ctx, ref, s, gray)
        return True
    if not dense:
        return False
    # the corners do not pin the reference down (they slide along long straight edges):
    # align it densely and track corners seeded from the result that it confirms
    if not refine_reduced(ctx, ref, s, gray):
        return False
    seed_confirmed(ctx, ref, s, gray)
    return True


def refine_blurred(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                   h_next: Array) -> bool:
    """:func:`refine` for a frame that may be smeared by motion: the warped reference
    is smeared alike, along the reference's motion to the next frame (``h_next``),
    over each share of the frame interval in ``TrackerConfig.blur_shares``."""
    if refine(ctx, ref, s, gray, levels=3):
        return True
    assert s.ref_from_undistorted is not None
    h0 = s.ref_from_undistorted
    a, b = outline_raw(ctx, ref, h0), outline_raw(ctx, ref, h_next)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    if not ok.any():
        return False
    d = np.median(b[ok] - a[ok], axis=0)
    for share in ctx.cfg.blur_shares:
        s.ref_from_undistorted = h0
        if refine(ctx, ref, s, gray, levels=3, blur=d * share):
            return True
    s.ref_from_undistorted = h0
    return False


def align_in_place(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                   polish: bool = False) -> bool:
    """Align the reference itself to the frame from where it is followed (its corners
    by Lucas-Kanade; then densely with ``polish``), and follow it from this frame on:
    anchored to the reference, not to earlier frames, so no error accumulates.

    The anchor frames' registration while tracking holds: starting from the tracked
    homography it needs no keypoints, which fail on a picture stretched at the edge of
    a fisheye view.  Where the tracked points run out, the fallback after keypoints
    failed (a pale or far picture gives too few).  Only the corners' alignment counts:
    the dense fallback, started from a frame-old estimate without keypoints to confirm
    it, can settle well off on a far, dark picture."""
    h0 = s.ref_from_undistorted
    if not refine(ctx, ref, s, gray, dense=False, polish=polish):
        s.ref_from_undistorted = h0
        return False
    s.since_anchor = 0
    s.origin, s.origin_gray = s.raw.copy(), gray
    return True


def align_corners(ctx: Context, ref: PreparedReference, s: RefState, warped: NDArray[np.uint8],
                  crop: NDArray[np.uint8], inside: NDArray[np.uint8], mx: NDArray[np.float32],
                  my: NDArray[np.float32], x0: int, y0: int, levels: int) -> bool:
    """Lucas-Kanade from the warped reference's corners to the frame crop (forward-
    backward checked); the correspondences are adopted when they give a valid homography."""
    area = float(np.count_nonzero(inside))
    spacing = max(3.0, 0.5 * np.sqrt(area / ctx.cfg.track_points))
    pts = cv2.goodFeaturesToTrack(warped, ctx.cfg.track_points, ctx.cfg.corner_quality, spacing, mask=inside,
                                  blockSize=5)
    if pts is None or len(pts) < ctx.cfg.min_inliers:
        return False
    win = (ctx.cfg.lk_window,) * 2
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
    nxt, ok1, _ = cv2.calcOpticalFlowPyrLK(warped, crop, pts, None, winSize=win,
                                           maxLevel=levels, criteria=crit)
    back, ok2, _ = cv2.calcOpticalFlowPyrLK(crop, warped, nxt, None, winSize=win,
                                            maxLevel=levels, criteria=crit)
    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
    good = ok1.ravel().astype(bool) & ok2.ravel().astype(bool) & (fb < 0.5)
    if good.sum() < ctx.cfg.min_inliers:
        return False
    ref_xy = ref_coords(mx, my, pts.reshape(-1, 2)[good])
    return adopt(ctx, ref, s, nxt.reshape(-1, 2)[good] + [x0, y0], ref_xy)


def refine_reduced(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                   blur: Array | None = None) -> bool:
    """Align the reference densely (ECC, Evangelidis & Psarakis 2008) from where
    ``s.ref_from_undistorted`` puts it, on its view warped straight at most
    ``dense_max_px`` large (:func:`~gazemap.tracking.view.warp_reduced`), and adopt the
    alignment's correspondences.  ``blur`` (px, a vector) smears the warped reference
    along it first, reduced with the view, as motion smears the frame: corners and blobs
    are gone in such a frame, intensities remain.  False where too little of the smeared
    picture stays in view or the alignment fails, the state then as it was."""
    assert s.ref_from_undistorted is not None
    small = warp_reduced(ctx, ref, s.ref_from_undistorted, gray, ctx.cfg.dense_max_px)
    if small is None:
        return False
    view, small_from_crop = small
    if blur is not None:
        f = reduction(small_from_crop)
        image, inside = smear_along(view.image, view.inside, blur * f, ctx.cfg.min_smear_px * f)
        smeared = np.hypot(*blur) >= ctx.cfg.min_smear_px
        if smeared and np.count_nonzero(inside) < ctx.cfg.min_view_pixels * f * f:
            return False
        view = view._replace(image=image, inside=inside)
    pairs = view_pairs(ctx, view, small_from_crop, match_levels(view.image, view.crop, view.inside > 0),
                       view.crop, probe=blur is None)
    return pairs is not None and adopt(ctx, ref, s, *pairs)


def view_pairs(ctx: Context, view: Warped, small_from_crop: Array | None,
               warped: NDArray[np.uint8] | NDArray[np.float32], crop: NDArray[np.uint8] | NDArray[np.float32],
               iterations: int | None = None, inverse: bool = False,
               probe: bool = False) -> tuple[Array, Array] | None:
    """:func:`ecc_pairs` on a view made by :func:`~gazemap.tracking.view.warp_reduced`
    (``warped`` and ``crop``: its images as the caller prefiltered them; ``small_from_crop``:
    its reduction, None for none), the correspondences (raw frame pixels, reference
    pixels) carried back to the frame's pixels."""
    pairs = ecc_pairs(ctx, warped, crop, view.inside, view.mx, view.my, 0, 0, iterations, inverse, probe)
    if pairs is None:
        return None
    frame_xy = pairs[0] if small_from_crop is None else apply(np.linalg.inv(small_from_crop), pairs[0])
    return frame_xy + view.origin, pairs[1]


def ecc_pairs(ctx: Context, warped: NDArray[np.uint8] | NDArray[np.float32],
              crop: NDArray[np.uint8] | NDArray[np.float32], inside: NDArray[np.uint8],
              mx: NDArray[np.float32], my: NDArray[np.float32], x0: int, y0: int,
              iterations: int | None = None, inverse: bool = False,
              probe: bool = False) -> tuple[Array, Array] | None:
    """ECC's alignment of the warped reference to the frame crop as correspondences
    (raw frame pixels, reference pixels) on a grid of it (``dense_grid`` a side); None where it fails
    or correlates below ``blur_min_correlation``.  ``inverse``: by ECC's inverse
    compositional form, ``probe``: given up early where it is far from holding (:func:`_ecc`)."""
    most = ctx.cfg.dense_iterations if iterations is None else iterations
    found = coarse_to_fine(ctx, warped, crop, inside, most, inverse, probe)
    if found is None or found[0] < ctx.cfg.blur_min_correlation:
        return None
    hh, ww = inside.shape
    # on whole crop pixels, where the maps give each point's reference coordinates
    n = ctx.cfg.dense_grid
    gx, gy = np.meshgrid(np.linspace(0, ww - 1, n).round().astype(int),
                         np.linspace(0, hh - 1, n).round().astype(int))
    keep = inside[gy, gx].ravel() > 0
    cx, cy = gx.ravel()[keep], gy.ravel()[keep]
    if len(cx) < ctx.cfg.min_inliers:
        return None
    frame_xy = apply(found[1], np.column_stack([cx, cy])) + [x0, y0]
    return frame_xy, np.column_stack([mx[cy, cx], my[cy, cx]])


def _ecc(ctx: Context, warped: NDArray[np.uint8] | NDArray[np.float32],
         crop: NDArray[np.uint8] | NDArray[np.float32], mask: NDArray[np.uint8], warp: Array,
         iterations: int, inverse: bool, probe: bool = False) -> tuple[float, Array] | None:
    """One ECC alignment (homography) from ``warp``: its coefficient and the warp, None
    where it fails.  ``inverse``: by the inverse compositional form
    (:func:`~gazemap.tracking.ecc.ecc_homography`: a third of the cost, for the tracked
    frames, which start within a pixel or two of the answer), else by OpenCV's forward
    additive one (registrations and smeared frames, which start farther off, where the
    template's gradients alone steer worse than the image's: docs/decisions.md).  With
    ``probe`` (an alignment that starts within a few pixels: a registration's polish, not
    a smeared frame's, whose start may lie far off on a soft picture), given up after
    ``dense_probe_iterations`` below ``dense_probe_correlation``, and otherwise run
    again from the start, so that what holds is as without the probe."""
    if inverse:
        return ecc_homography(warped, crop, mask, warp, iterations)
    first = ctx.cfg.dense_probe_iterations
    if probe and iterations > first:
        found = _opencv_ecc(warped, crop, mask, warp, first)
        if found is None or found[0] < ctx.cfg.dense_probe_correlation:
            return None
    return _opencv_ecc(warped, crop, mask, warp, iterations)


def _opencv_ecc(warped: NDArray[np.uint8] | NDArray[np.float32],
                crop: NDArray[np.uint8] | NDArray[np.float32], mask: NDArray[np.uint8], warp: Array,
                iterations: int) -> tuple[float, Array] | None:
    """OpenCV's ECC alignment (homography) from ``warp`` for at most ``iterations``; None
    where it fails."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, 1e-5)
    try:
        cc, found = cv2.findTransformECC(warped, crop, warp.astype(np.float32), cv2.MOTION_HOMOGRAPHY,
                                         crit, mask, 5)
    except cv2.error:
        return None
    return float(cc), found.astype(np.float64)


def coarse_to_fine(ctx: Context, warped: NDArray[np.uint8] | NDArray[np.float32],
                   crop: NDArray[np.uint8] | NDArray[np.float32], mask: NDArray[np.uint8],
                   iterations: int, inverse: bool = False, probe: bool = False) -> tuple[float, Array] | None:
    """ECC's homography from ``warped`` to ``crop`` (same size, ``mask`` on ``warped``)
    and its coefficient; None where it fails.  Images of more than twice
    ``dense_coarse_px`` pixels are aligned first on their reduction to that many, then
    by at most ``dense_fine_iterations`` at full size from there: each iteration costs
    in proportion to the pixels, and one that starts within a pixel of the answer
    needs few.  ``inverse``: by ECC's inverse compositional form, ``probe``: given up
    early where it is far from holding (:func:`_ecc`)."""
    scale = work_scale(mask.shape, ctx.cfg.dense_coarse_px)
    if scale > 0.5 ** 0.5:
        return _ecc(ctx, warped, crop, mask, np.eye(3), iterations, inverse, probe)
    (w_small, c_small), small = reduced((warped, crop), mask, scale)
    assert small is not None
    s_mask, small_from_crop = small
    coarse = _ecc(ctx, w_small, c_small, s_mask, np.eye(3), iterations, inverse, probe)
    if coarse is None:
        return None
    start = np.linalg.inv(small_from_crop) @ coarse[1] @ small_from_crop
    return _ecc(ctx, warped, crop, mask, start / start[2, 2], ctx.cfg.dense_fine_iterations, inverse)


def polish_dense(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> None:
    """Align the reference densely from where its corners put it, and seed the tracked
    points afresh from that (those the warped reference confirms); left as it was
    where the dense alignment fails.  Every pixel's intensity pins a picture down
    better than its corners do, a smooth, dark picture most.  (Keeping the corners and
    giving them reference coordinates from the dense alignment instead was less
    precise.)"""
    kept = (s.ref_from_undistorted, s.raw, s.ref, s.velocity, s.origin)
    if refine_reduced(ctx, ref, s, gray):
        seed_confirmed(ctx, ref, s, gray)
    else:
        s.ref_from_undistorted, s.raw, s.ref, s.velocity, s.origin = kept


def aligned_smeared(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState,
                    gray: NDArray[np.uint8], h: Array) -> bool:
    """Align the reference from ``h`` in a frame smeared by the view's motion (the
    warped reference smeared alike over each of ``blur_shares``, then not), kept only
    where pinned down (:func:`whole_aligned`); the aligned points are followed on.
    Where it fails the state is left as it was."""
    smears: list[Array | None] = [chunk.gate.step * share
                                  for share in sorted(ctx.cfg.blur_shares, reverse=True)]
    before = s.saved()
    for blur in smears + [None]:
        if whole_aligned(ctx, ref, s, gray, h, blur):
            s.since_anchor = 0
            s.origin, s.origin_gray = s.raw.copy(), gray
            return True
    s.restore(before)
    return False


def whole_aligned(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8], h: Array,
                  blur: Array | None) -> bool:
    """Align the reference from ``h`` (smeared by ``blur``), again from each result
    (``whole_passes``), and keep it only where it is pinned down: the frame correlates
    with it by ``blur_min_correlation`` and, shifted by a tenth of its size, by no more
    than ``whole_max_shifted`` of that.

    A pass that turns an alignment that holds (the whole picture correlates by
    ``blur_min_correlation``) into one that does not is dropped: ECC counts only the
    part of the picture still inside the frame crop it was given, and on a soft
    picture, which correlates almost as well a little off, a pass could run tens of
    pixels away (on an AMD EPYC, 74 reference px on the soft glow of the tests) while
    that part correlated at 0.996 and the whole picture at 0.66."""
    least = ctx.cfg.blur_min_correlation
    s.ref_from_undistorted = h
    if not refine(ctx, ref, s, gray, levels=3, blur=blur):
        return False
    assert s.ref_from_undistorted is not None
    peak, shifted = distinctness(ctx, ref, s.ref_from_undistorted, gray, blur)
    for _ in range(ctx.cfg.whole_passes):  # each pass starts closer: more precise
        before = s.saved()
        if refine(ctx, ref, s, gray, levels=3, blur=blur):
            assert s.ref_from_undistorted is not None
            after = distinctness(ctx, ref, s.ref_from_undistorted, gray, blur)
            if after[0] >= least or peak < least:
                peak, shifted = after
                continue
        s.restore(before)
    return peak >= least and shifted <= ctx.cfg.whole_max_shifted * peak


def distinctness(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8],
                 blur: Array | None) -> tuple[float, float]:
    """Correlation of the frame with the reference warped by ``h`` (smeared by
    ``blur``), and the highest with it shifted by a tenth of its size up, down, left or
    right."""
    view = warp_reference(ctx, ref, h, gray)
    if view is None:
        return 0.0, 1.0
    _, crop, warped, inside, _, _ = view
    warped, inside = smear_along(warped, inside, blur, ctx.cfg.min_smear_px)
    ys, xs = np.nonzero(inside)
    if len(xs) < ctx.cfg.min_view_pixels:
        return 0.0, 1.0
    d = max(2, int(0.1 * min(np.ptp(xs), np.ptp(ys))))
    shifts = ((d, 0), (-d, 0), (0, d), (0, -d))
    shifted = [correlation(warped, crop, xs, ys, dx, dy) for dx, dy in shifts]
    return correlation(warped, crop, xs, ys, 0, 0), max(shifted)
