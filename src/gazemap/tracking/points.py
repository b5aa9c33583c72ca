"""A reference's tracked points: followed from frame to frame (:func:`track`), seeded on
the frame where it was aligned, checked against the reference warped in, and turned into
its homography."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import in_mask
from ..geometry import apply
from .flow import followed
from .homography import Estimate, estimate
from .pixels import high_passed, match_levels
from .prepared import PreparedReference
from .state import Array, Context, RefState
from .view import Warped, crop_box, outline_raw, ref_maps, seen_raw, validated, warp_reference

__all__ = ["Flow", "track", "keep_points", "seed_points", "seed_confirmed", "fit_points", "adopt",
           "flow_from_reference"]


@dataclass
class Flow:
    """Tracked points followed from the warped reference into the frame crop at ``origin``
    (frame px): where they start and end (crop px), which held (found, within
    ``fb_max_px``), the mask of the picture in the crop and its reference coordinates."""

    origin: Array
    """(N, 2): the offset from the crop's pixels to the frame's at each point."""
    start: NDArray[np.float32]
    end: NDArray[np.float32]
    held: NDArray[np.bool_]
    inside: NDArray[np.uint8]
    mx: NDArray[np.float32]
    my: NDArray[np.float32]


def track(ctx: Context, s: RefState, prev: NDArray[np.uint8], gray: NDArray[np.uint8],
          ref: PreparedReference) -> int:
    """Follow the points into ``gray``: from the frame they were seeded in where the
    state keeps it (one flow step from the registration, so tracking errors do not add
    up between anchor frames), else from ``prev``; guessed where they were plus their
    last motion."""
    cfg = ctx.cfg
    src_img, src = prev, s.raw
    if s.origin is not None and s.origin_gray is not None:
        src_img, src = s.origin_gray, s.origin
    guess = (s.raw + s.velocity).astype(np.float32)
    x0, y0, x1, y1 = crop_box(ctx, np.vstack([src.reshape(-1, 2), guess.reshape(-1, 2)]),
                                margin=2.0 * cfg.lk_window)
    off = np.array([x0, y0], np.float32)
    a, b = src_img[y0:y1, x0:x1], gray[y0:y1, x0:x1]
    nxt, good = followed(a, b, src - off, guess - off, cfg.lk_window, cfg.lk_levels, cfg.fb_max_px)
    keep_points(s, good, nxt + off)
    if len(s.raw) < cfg.min_kept:
        return len(s.raw)
    und = ctx.camera.undistorted_from_raw(s.raw.reshape(-1, 2), ctx.p)
    est, inl = estimate(und, s.ref, cfg.track_ransac_px * ctx.px, cfg.min_kept, cfg.track_min_inlier_ratio)
    if est:
        est = validated(ctx, est, ref, s.ref[inl])
    if not est:
        return 0
    keep_points(s, inl)
    s.ref_from_undistorted = est.h
    return est.inliers


def keep_points(s: RefState, keep: NDArray[np.bool_] | NDArray[np.intp],
                moved_to: NDArray[np.float32] | None = None) -> None:
    """Keep the points selected by ``keep``, moved to ``moved_to`` where given."""
    if moved_to is not None:
        s.velocity = (moved_to - s.raw)[keep]
        s.raw = moved_to[keep]
    else:
        s.raw, s.velocity = s.raw[keep], s.velocity[keep]
    s.ref = s.ref[keep]
    if s.origin is not None:
        s.origin = s.origin[keep]


def seed_points(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> None:
    """Corners inside the reference's outline, with reference coordinates from s.ref_from_undistorted."""
    assert s.ref_from_undistorted is not None
    raw = outline_raw(ctx, ref, s.ref_from_undistorted)
    ok = np.isfinite(raw).all(axis=1)
    s.raw, s.ref = np.zeros((0, 1, 2), np.float32), np.zeros((0, 2))
    s.velocity, s.origin, s.coasted = s.raw.copy(), None, 0
    partly = not ok.all()  # part of the outline out of the lens's sight
    if partly:
        raw = seen_raw(ctx, ref, s.ref_from_undistorted)
        ok = np.isfinite(raw).all(axis=1)
    if ok.sum() < 3:
        return
    x0, y0, x1, y1 = crop_box(ctx, raw[ok], margin=0.0)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return
    if partly:  # the crop's pixels that see the picture, from their reference coordinates
        mx, my = ref_maps(ctx, s.ref_from_undistorted, x0, y0, x1, y1)
        rw, rh = ref.reference.size
        mask = ((mx >= 0) & (mx < rw) & (my >= 0) & (my < rh)).astype(np.uint8) * 255
    else:
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(mask, [np.round(raw[ok] - [x0, y0]).astype(np.int32)], 255)
    mask = cv2.erode(mask, np.ones((5, 5), np.uint8))
    area = float(np.count_nonzero(mask))
    spacing = max(3.0, 0.5 * np.sqrt(area / ctx.cfg.track_points))
    pts = cv2.goodFeaturesToTrack(gray[y0:y1, x0:x1], ctx.cfg.track_points, ctx.cfg.corner_quality, spacing,
                                  mask=mask, blockSize=5)
    if pts is None:
        return
    pts = pts.reshape(-1, 2).astype(np.float64) + [x0, y0]
    und = ctx.camera.undistorted_from_raw(pts, ctx.p)
    finite = np.asarray(np.isfinite(und).all(axis=1), bool)
    ref_xy = apply(s.ref_from_undistorted, np.where(finite[:, None], und, 0.0))
    good = finite & in_mask(ref.reference.mask, ref_xy)
    s.raw = pts[good].astype(np.float32).reshape(-1, 1, 2)
    s.ref = ref_xy[good]
    s.velocity = np.zeros_like(s.raw)


def seed_confirmed(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> None:
    """Seed corners on the frame from a dense alignment (:func:`seed_points`) and keep those
    that the warped reference confirms: Lucas-Kanade from it to the frame stays within
    ``fb_max_px`` of each.  Corners seeded on the frame may lie on someone in front of
    the picture; unchecked, they drag the homography along with the passer-by."""
    seed_points(ctx, ref, s, gray)
    flow = flow_from_reference(ctx, ref, s, gray, levels=1)
    if flow is not None:
        keep_points(s, flow.held)


def fit_points(ctx: Context, ref: PreparedReference, frame_raw: Array, ref_xy: Array,
               least: int) -> tuple[Estimate, NDArray[np.intp]]:
    """The validated homography of correspondences (raw frame pixels, reference pixels)
    with at least ``least`` inliers (half of them or more), and the inliers' indices."""
    und = ctx.camera.undistorted_from_raw(frame_raw, ctx.p)
    fin = np.isfinite(und).all(axis=1)
    est, inl = estimate(und[fin], ref_xy[fin], ctx.cfg.track_ransac_px * ctx.px, least,
                        ctx.cfg.track_min_inlier_ratio)
    if est:
        est = validated(ctx, est, ref, ref_xy[fin][inl])
    return est, np.nonzero(fin)[0][inl]


def adopt(ctx: Context, ref: PreparedReference, s: RefState, frame_raw: Array, ref_xy: Array) -> bool:
    """Take the homography of correspondences (raw frame pixels, reference pixels) when
    it is valid; its inliers become the tracked points."""
    est, keep = fit_points(ctx, ref, frame_raw, ref_xy, ctx.cfg.min_inliers)
    if not est:
        return False
    s.ref_from_undistorted = est.h
    s.raw = frame_raw[keep].astype(np.float32).reshape(-1, 1, 2)
    s.ref = ref_xy[keep]
    s.velocity = np.zeros_like(s.raw)
    s.origin = None
    s.coasted = 0
    return True


def flow_from_reference(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                        levels: int, fill: bool = False, highpass: float = 0.0,
                        view: Warped | None = None, offsets: Array | None = None) -> Flow | None:
    """Lucas-Kanade from the reference, warped into the frame by ``s.ref_from_undistorted``, to the frame,
    starting at the tracked points where they are (``levels`` pyramid levels); with
    ``fill`` the frame fills the warped image outside the picture, with ``highpass``
    (px) both lose their shading (a Gaussian of that sigma subtracted); ``view``: the
    reference warped in by ``s.ref_from_undistorted``, where already at hand, with
    ``offsets`` (N, 2) from its pixels to the raw frame's at each point where it is not
    one crop (:func:`~gazemap.tracking.view.warp_at_points`)."""
    assert s.ref_from_undistorted is not None
    if not len(s.raw):
        return None
    if view is None:
        view = warp_reference(ctx, ref, s.ref_from_undistorted, gray)
    if view is None:
        return None
    origin, crop, warped, inside, mx, my = view
    warped = match_levels(warped, crop, inside > 0)
    if fill:
        warped = np.where(inside > 0, warped, crop)
    if highpass > 0:
        warped, crop = high_passed(warped, highpass), high_passed(crop, highpass)
    raw = s.raw.reshape(-1, 2)
    off = np.broadcast_to(np.asarray(origin, np.float64), raw.shape) if offsets is None else offsets
    p = (raw - off).astype(np.float32).reshape(-1, 1, 2)
    win = (ctx.cfg.lk_window,) * 2
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
    nxt, ok, _ = cv2.calcOpticalFlowPyrLK(warped, crop, p, p.copy(), winSize=win, maxLevel=levels,
                                          criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    moved = np.linalg.norm((nxt - p).reshape(-1, 2), axis=1)
    held = ok.ravel().astype(bool) & (moved < ctx.cfg.fb_max_px)
    return Flow(off, p.reshape(-1, 2), nxt.reshape(-1, 2), held, inside, mx, my)
