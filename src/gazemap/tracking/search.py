"""Finding a reference in a frame by its keypoints: in the region where it is expected
(:func:`register_in_region`), and, where it is not located, in the whole frame with ORB,
around the gaze with SIFT and as a whole picture (:func:`search_reference`), repeated
only when the view has changed (:func:`search_due`)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from .align import aligned_smeared, refine
from .features import Features, bit_signs, detect, detect_orb
from .homography import Estimate, estimate
from .motion import line_kernel, moving_fast
from .points import seed_confirmed
from .prepared import PreparedReference
from .state import Array, ChunkState, Context, RefState
from .view import box_around, region_box, validated

__all__ = ["FrameFeatures", "register_in_region", "register", "accept", "estimated", "search_due",
           "search_reference", "search_orb", "find_whole", "whole_candidates"]


class FrameFeatures:
    """Search features of one frame, computed at most once and only when needed."""

    def __init__(self, ctx: Context, gray: NDArray[np.uint8], gaze: Array | None):
        self._ctx, self._gray, self._gaze = ctx, gray, gaze
        self._orb: tuple[Array, NDArray[np.uint8]] | None = None
        self._signs: NDArray[np.float32] | None = None
        self._window: Features | None = None

    @property
    def gaze(self) -> Array | None:
        """The frame's gaze point (raw px), or None where it has none."""
        return self._gaze

    def orb(self) -> tuple[Array, NDArray[np.uint8]]:
        """The frame's ORB keypoints and their descriptors."""
        if self._orb is None:
            # at the size of a 1280 px wide view, whatever the video's: bounded work a frame
            scale = min(1.0, 1.0 / self._ctx.px)
            img = self._gray if scale == 1.0 else cv2.resize(self._gray, None, fx=scale, fy=scale,
                                                             interpolation=cv2.INTER_AREA)
            pts, desc = detect_orb(img, self._ctx.cfg.orb_features)
            if scale != 1.0:
                back = [self._gray.shape[1] / img.shape[1], self._gray.shape[0] / img.shape[0]]
                pts = (pts + 0.5) * back - 0.5
            self._orb = pts, desc
        return self._orb

    def orb_signs(self) -> NDArray[np.float32]:
        """The frame's ORB descriptors as :func:`bit_signs`, for exact matching."""
        if self._signs is None:
            self._signs = bit_signs(self.orb()[1])
        return self._signs

    def window(self) -> Features | None:
        """SIFT features in the window around the gaze (None without gaze or window)."""
        if self._gaze is None:
            return None
        if self._window is None:
            cam, cfg = self._ctx.camera, self._ctx.cfg
            box = box_around(self._gaze, 0.5 * cfg.gaze_window_px * self._ctx.px, cam.width, cam.height)
            if box is None:
                return None
            x0, y0, x1, y1 = box
            # the window's side grows with the view's width: detected at a 1280 px view's size
            f = detect(self._gray[y0:y1, x0:x1], cfg.frame_features, None,
                       min(1.0, 1.0 / self._ctx.px), cfg.sift_contrast)
            self._window = Features(f.points + [x0, y0], f.descriptors)
        return self._window


def register_in_region(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
                       h: Array | None = None) -> Estimate:
    """Register in the region where the reference is expected (by ``s.ref_from_undistorted``, or ``h``),
    at full resolution."""
    h = s.ref_from_undistorted if h is None else h
    assert h is not None
    box = region_box(ctx, ref, h, pad=ctx.cfg.region_pad)
    if box is None:
        return Estimate(None, 0, 0, "reference out of view")
    x0, y0, x1, y1 = box
    area = (x1 - x0) * (y1 - y0)
    side = ctx.cfg.region_sift_side
    scale = float(min(1.0, np.sqrt(side * side * min(ctx.px, 1.0)**2 / max(area, 1))))
    feats = detect(gray[y0:y1, x0:x1], ctx.cfg.frame_features, None, scale,
                   ctx.cfg.sift_contrast)
    feats = Features(feats.points + [x0, y0], feats.descriptors)
    return register(ctx, ref, s, gray, feats)


def register(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
             feats: Features) -> Estimate:
    """Register the reference from the frame's SIFT features ``feats`` (:func:`accept`)."""
    q, t = ref.index.match(feats, ctx.cfg.ratio)
    return accept(ctx, ref, s, gray, feats.points[q], ref.index.features.points[t])


def accept(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8], frame_pts: Array,
           ref_pts: Array) -> Estimate:
    """Estimate ``ref_from_undistorted`` from matches (:func:`estimated`); on success take
    it, align the reference from it (:func:`refine`), and seed the tracked points from the
    alignment, or, where it fails, from the keypoints' homography (those the reference
    confirms)."""
    est = estimated(ctx, ref, frame_pts, ref_pts)
    if est:
        s.ref_from_undistorted, s.since_anchor = est.h, 0
        if not refine(ctx, ref, s, gray, polish=bool(ctx.cfg.polish)):
            seed_confirmed(ctx, ref, s, gray)
        s.origin, s.origin_gray = s.raw.copy(), gray
    return est


def estimated(ctx: Context, ref: PreparedReference, frame_pts: Array, ref_pts: Array) -> Estimate:
    """``ref_from_undistorted`` from matches (raw frame px, reference px) by MAGSAC, where
    it is a plausible view of the reference (:func:`~gazemap.tracking.view.validated`)."""
    cfg = ctx.cfg
    if len(frame_pts) < cfg.min_inliers:
        return Estimate(None, 0, len(frame_pts), "too few matches")
    und = ctx.camera.undistorted_from_raw(frame_pts, ctx.p)
    finite = np.isfinite(und).all(axis=1)
    est, inl = estimate(und[finite], ref_pts[finite], cfg.ransac_px * ctx.px,
                        cfg.min_inliers, cfg.min_inlier_ratio)
    return validated(ctx, est, ref, ref_pts[finite][inl]) if est else est


def search_due(ctx: Context, chunk: ChunkState, s: RefState) -> bool:
    """Whether a reference that is not located is searched for in this frame: not before
    ``search_interval`` frames since the last search (one where the view has sharpened),
    then where the view has moved, sharpened or changed, or after ``search_max_interval``
    frames."""
    cfg = ctx.cfg
    sharper = chunk.gate.sharpness > cfg.sharpened_ratio * s.sharpness_at_search  # motion blur has passed
    if s.since_search < (1 if sharper else cfg.search_interval):
        return False
    moved = chunk.gate.total - s.motion_at_search >= cfg.search_motion_px * ctx.px
    changed = chunk.gate.changed(s.view_at_search, cfg.search_change)
    return moved or sharper or changed or s.since_search >= cfg.search_max_interval


def search_reference(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState,
                     gray: NDArray[np.uint8], search: FrameFeatures) -> Estimate:
    """Search the frame for a reference that is not located: ORB over the whole frame, then
    SIFT where it was lost (until the view moves on), then SIFT and the whole picture around
    the gaze."""
    est = search_orb(ctx, ref, s, gray, search)
    if est:
        return est
    cfg = ctx.cfg
    if s.where_lost is not None and chunk.gate.total - s.motion_at_loss > cfg.lost_motion_px * ctx.px:
        s.where_lost = None  # the view has moved on from where it was lost
    if s.where_lost is not None:
        est = register_in_region(ctx, ref, s, gray, s.where_lost)
        if est:
            s.where_lost = None
            return est
    moved = chunk.gate.total - s.motion_at_window >= cfg.window_motion_px * ctx.px
    changed = chunk.gate.changed(s.view_at_window, cfg.window_change)
    if not (moved or changed or s.since_window >= cfg.window_max_interval):
        return est
    window = search.window()
    if window is None:
        return est
    s.since_window, s.motion_at_window = 0, chunk.gate.total
    s.view_at_window = chunk.gate.small
    est = register(ctx, ref, s, gray, window)
    if est or not cfg.whole_search or search.gaze is None:
        return est
    if not moving_fast(ctx, chunk):
        return est  # a sharp view: SIFT found what can be found
    return find_whole(ctx, chunk, ref, s, gray, search.gaze) or est


def search_orb(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
               search: FrameFeatures) -> Estimate:
    """Search the whole frame for the reference by ORB: first screened by hashing
    (:meth:`~gazemap.tracking.features.OrbIndex.screen`, a fifth of the exact match's
    cost), and only where those matches give a plausible view (:func:`estimated`)
    matched exactly and accepted (:func:`accept`): nearly every search looks for a
    reference that is not in view, and wherever one is, the exact match decides its
    registration."""
    pts, desc = search.orb()
    q, t = ref.orb.screen(desc, ctx.cfg.orb_ratio)
    screened = estimated(ctx, ref, pts[q], ref.orb.points[t])
    if not screened:
        return screened
    q, t = ref.orb.match(search.orb_signs(), ctx.cfg.orb_ratio)
    return accept(ctx, ref, s, gray, pts[q], ref.orb.points[t])


def find_whole(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
               gaze: Array) -> Estimate:
    """Find the reference as a whole picture around the gaze where its keypoints fail
    (alike blobs that the ratio test rejects, a smear): the reference, smeared along the
    view's motion, is matched as a template at the sizes of ``whole_widths_px``, and the
    best place is aligned to the frame as in backfill (:func:`whole_aligned`)."""
    for h in whole_candidates(ctx, chunk, ref, gray, gaze):
        if validated(ctx, Estimate(h, 4, 4), ref) and aligned_smeared(ctx, chunk, ref, s, gray, h):
            assert s.ref_from_undistorted is not None
            return Estimate(s.ref_from_undistorted, len(s.raw), len(s.raw))
    s.ref_from_undistorted = None
    return Estimate(None, 0, 0, "not found as a whole picture")


def whole_candidates(ctx: Context, chunk: ChunkState, ref: PreparedReference, gray: NDArray[np.uint8],
                     gaze: Array) -> list[Array]:
    """``ref_from_undistorted`` of the places around the gaze where the reference, seen
    upright, fits best as a template (``whole_candidates`` of them, best first)."""
    cfg, cam = ctx.cfg, ctx.camera
    scale = cfg.whole_scale
    around = box_around(gaze, 0.5 * cfg.whole_window_px * ctx.px, cam.width, cam.height)
    if around is None:
        return []
    x0, y0, x1, y1 = around
    win = cv2.resize(gray[y0:y1, x0:x1], None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    rw, rh = ref.reference.size
    smear = chunk.gate.step * scale * 0.5  # about the middle of the exposures' smear
    found = []
    for width in np.geomspace(*cfg.whole_widths_px, cfg.whole_sizes) * ctx.px * scale:
        tw, th = int(round(width)), int(round(width * rh / rw))
        if tw >= win.shape[1] or th >= win.shape[0] or min(tw, th) < 8:
            continue
        t = cv2.resize(ref.reference.gray, (tw, th), interpolation=cv2.INTER_AREA)
        if np.hypot(*smear) >= cfg.min_smear_px:
            t = cv2.filter2D(t, -1, line_kernel(smear), borderType=cv2.BORDER_REPLICATE)
        score = cv2.matchTemplate(win, t, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(score)
        if best >= cfg.whole_min_score:
            found.append((best, bx, by, tw, th))
    found.sort(key=lambda c: -c[0])
    out = []
    for _, bx, by, tw, th in found[:cfg.whole_candidates]:
        box = np.array([[bx, by], [bx + tw, by], [bx + tw, by + th], [bx, by + th]], np.float64)
        raw = box / scale + [x0, y0]
        und = cam.undistorted_from_raw(raw, ctx.p)
        if not np.isfinite(und).all():
            continue
        corners = np.array([[0, 0], [rw, 0], [rw, rh], [0, rh]], np.float32)
        out.append(cv2.getPerspectiveTransform(und.astype(np.float32), corners).astype(np.float64))
    return out
