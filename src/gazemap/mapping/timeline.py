"""Gaze in time between frames: each sample's place on a reference, blended from the
homographies of the frames around its own time.

:func:`located_positions` is the whole of it; the rest are its steps (the cubic through
four frames, the homography of the sample's own time through the reference's moving
corners, the straight line at the edge of a located run).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._imaging import within_grown
from ..geometry import apply_each, convex, image_corners, inverse

__all__ = ["located_positions"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
CUBIC_REACH = 3.0
"""The default of ``MapConfig.cubic_reach`` (reference sizes)."""


def located_positions(h_frames: Array, f0: int, i0: NDArray[np.intp], i1: NDArray[np.intp],
                       w: Array, und: Array, in_section: NDArray[np.bool_],
                       frame_times: Array | None = None, size: tuple[int, int] | None = None,
                       reach: float = CUBIC_REACH, region: Array | None = None) -> Array:
    """Reference positions (N, 2) of samples, blended from the frames around them; NaN
    where the reference is not located at the sample's time.

    With ``frame_times`` (of the whole recording), a sample whose two frames and their
    outer neighbours are all located is placed on the cubic through the four positions
    at their times: the head accelerates within a frame interval (a walk's bob, ~4 Hz),
    which the straight line between two frames misses by a few tenths of a pixel; with
    the reference's ``size``, it is mapped through the homography of its own time, from
    the reference's corners on the cubic through the four frames
    (:func:`_through_moving_corners`), and on the cubic through positions only where
    those corners do not outline a view and all four positions lie within ``reach`` of
    the reference (:func:`near_reference`).  Elsewhere the two frames are blended linearly.
    Where only the nearer one is located, a sample at the edge of a located run, it is
    moved on along the run's two outermost frames (with ``frame_times``; else the nearer
    frame is taken), which follows the picture's motion there better than holding it."""
    n = len(und)
    out = np.full((n, 2), np.nan)
    last = len(h_frames) - 1
    k0, k1 = np.clip(i0 - f0, 0, last), np.clip(i1 - f0, 0, last)
    p0 = apply_each(h_frames[k0], und)
    p1 = apply_each(h_frames[k1], und)
    ok0, ok1 = np.isfinite(p0).all(axis=1), np.isfinite(p1).all(axis=1)
    both = ok0 & ok1
    out[both] = (1 - w[both, None]) * p0[both] + w[both, None] * p1[both]
    only0 = ok0 & ~ok1 & (w < 0.5)
    only1 = ok1 & ~ok0 & (w >= 0.5)
    out[only0], out[only1] = p0[only0], p1[only1]
    if frame_times is not None:
        ft = frame_times[f0:f0 + len(h_frames)]  # the section's frames, as h_frames
        t = (1 - w) * ft[k0] + w * ft[k1]  # each sample's time
        _extrapolate_edges(out, h_frames, ft, k0, only0, -1, und, t)
        _extrapolate_edges(out, h_frames, ft, k1, only1, 1, und, t)
        cubic = both & (k1 == k0 + 1) & (k0 >= 1) & (k1 < last)
        idx = np.nonzero(cubic)[0]
        before = apply_each(h_frames[k0[idx] - 1], und[idx])
        after = apply_each(h_frames[k1[idx] + 1], und[idx])
        fin = np.isfinite(before).all(axis=1) & np.isfinite(after).all(axis=1)
        idx, before, after = idx[fin], before[fin], after[fin]
        nodes = np.stack([before, p0[idx], p1[idx], after], axis=1)  # (M, 4, 2)
        times = ft[(k0[idx] - 1)[:, None] + np.arange(4)]
        weights = _lagrange_weights(times, t[idx])
        near = near_reference(nodes, size, reach) if size is not None else np.ones(len(idx), bool)
        out[idx[near]] = np.einsum("mk,mkd->md", weights[near], nodes[near])
        if size is not None:
            corners = image_corners(size) if region is None else region
            _through_moving_corners(out, idx, weights, h_frames, k0[idx] - 1, und, corners)
    out[~in_section] = np.nan
    return out


def _through_moving_corners(out: Array, idx: NDArray[np.intp], weights: Array, h_frames: Array,
                            first: NDArray[np.intp], und: Array, ref_corners: Array) -> None:
    """Place samples ``idx`` through the homography of their own time: the reference's
    corners are put on the cubic through where the four frames ``first .. first + 3``
    (``weights`` at the samples' times) see them, and the gaze point is mapped through
    the homography from those corners.  The gaze point is mapped by the frames around it
    only where it lies: in a fast turn (100-130 px per frame across a 110 px picture) the
    outer frames see a gaze point on the picture 1-1.5 widths off it, where their
    homographies err by tens of pixels though they are within 2 px on the picture, and
    the cubic through those positions puts samples up to a width off.
    ``ref_corners`` (4, 2) are those of the part the homographies are measured on (a
    keyframe plane's region).  Samples whose corners straddle a frame's horizon, or
    whose cubic outline is not convex, keep where :func:`_located_positions` put them
    (the cubic through positions, or the straight line where those lie far off)."""
    frames = first[:, None] + np.arange(4)  # (M, 4), all located
    at = np.unique(frames)
    seen_at = np.full((len(h_frames), 4, 2), np.nan)
    seen_at[at] = _frame_corners(h_frames[at], ref_corners)  # each frame's once
    seen = seen_at[frames]  # (M, 4 frames, 4 corners, 2)
    corners = np.einsum("mk,mkcd->mcd", weights, seen)  # (M, 4, 2) at the samples' times
    ok = convex(corners)
    placed = apply_each(_ref_from_corners(corners[ok], ref_corners), und[idx[ok]])
    fin = np.isfinite(placed).all(axis=1)
    out[idx[ok][fin]] = placed[fin]


def _frame_corners(ref_from_frame: Array, ref_corners: Array) -> Array:
    """Where each homography (M, 3, 3) sees the reference's corners (4, 2) in the frame:
    (M, 4, 2), NaN where the corners straddle the frame's horizon or it is singular."""
    with np.errstate(invalid="ignore", divide="ignore"):
        hom = np.einsum("mij,kj->mki", inverse(ref_from_frame),
                        np.column_stack([ref_corners, np.ones(4)]))
        pts = hom[..., :2] / hom[..., 2:3]
    one_side = (np.sign(hom[..., 2]) == np.sign(hom[..., :1, 2])).all(axis=1)
    pts[~one_side] = np.nan
    return pts


def _ref_from_corners(frame_corners: Array, ref_corners: Array) -> Array:
    """Homographies (M, 3, 3) taking each outline (M, 4, 2, convex) onto ``ref_corners``
    (4, 2): the eight equations of the direct linear transform with h22 = 1, solved at
    once for all M (``cv2.getPerspectiveTransform`` takes one outline per call)."""
    m = len(frame_corners)
    a, b = np.zeros((m, 8, 8)), np.zeros((m, 8))
    ones = np.ones(m)
    for i, (u, v) in enumerate(ref_corners):
        xy = frame_corners[:, i]
        a[:, 2 * i, :3] = a[:, 2 * i + 1, 3:6] = np.column_stack([xy, ones])
        a[:, 2 * i, 6:], a[:, 2 * i + 1, 6:] = -u * xy, -v * xy
        b[:, 2 * i], b[:, 2 * i + 1] = u, v
    h = np.linalg.solve(a, b[..., None])[..., 0] if m else np.zeros((0, 8))
    return np.concatenate([h, ones[:, None]], axis=1).reshape(m, 3, 3)


def _extrapolate_edges(out: Array, h_frames: Array, frame_times: Array, k: NDArray[np.intp],
                       edge: NDArray[np.bool_], inward: int, und: Array, t: Array) -> None:
    """Place samples at the edge of a located run (``edge``: the frame beyond them is not
    located) on the line through the run's two outermost frames, ``k`` and ``k + inward``,
    instead of at frame ``k``'s position: in a turn the picture moves up to half a frame
    interval's motion (tens of pixels) between frame ``k`` and such a sample."""
    idx = np.nonzero(edge & (k + inward >= 0) & (k + inward < len(h_frames)))[0]
    if not idx.size:
        return
    inner = apply_each(h_frames[k[idx] + inward], und[idx])
    fin = np.isfinite(inner).all(axis=1)
    idx, inner = idx[fin], inner[fin]
    t_edge, t_inner = frame_times[k[idx]], frame_times[k[idx] + inward]
    s = (t[idx] - t_edge) / (t_edge - t_inner)  # frames k + inward, k at s = -1, 0
    out[idx] = out[idx] + s[:, None] * (out[idx] - inner)


def near_reference(nodes: Array, size: tuple[int, int], reach: float) -> NDArray[np.bool_]:
    """Which samples' positions (M, K, 2) all lie within a reference of ``size`` (W, H)
    grown by ``reach`` times its size on every side.  Far outside the picture a
    homography from a few points bunched in a corner of it extrapolates wildly, and the
    cubic through such a position swings through the picture between the frames around
    the sample: false hits.  Within that reach the cubic stands: in a fast turn a gaze
    point on the picture lies up to about a width and a half off it in the outer
    frames."""
    return np.asarray(within_grown(nodes, size, reach).all(axis=1))


def _lagrange_weights(nodes: Array, t: Array) -> Array:
    """Weights (M, K) of the polynomial through K values at ``nodes`` (M, K), at ``t`` (M,)."""
    k = nodes.shape[1]
    weights = np.ones_like(nodes)
    for a in range(k):
        for b in range(k):
            if a != b:
                weights[:, a] *= (t - nodes[:, b]) / (nodes[:, a] - nodes[:, b])
    return weights
