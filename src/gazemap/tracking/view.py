"""Where a reference lies in a frame: its outline and region in raw and undistorted
pixels, the crop around it, the reference warped into that crop (:class:`Warped`), and
whether a homography can be a view of it at all."""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import apply
from .homography import Estimate, plausible
from .pixels import small_from, work_scale
from .prepared import PreparedReference
from .state import Array, Context

__all__ = ["Warped", "outline_raw", "seen_raw", "border_on", "raw_of", "region_box", "region_seen",
           "disagreement", "crop_box", "box_around", "from_corners", "moved_by", "ref_maps", "ref_maps_at",
           "warp_reference", "warp_reduced", "warp_points", "warp_at_points", "validated"]


class Warped(NamedTuple):
    """The reference warped into a frame (:func:`warp_reference`)."""

    origin: tuple[int, int]
    """The crop's corner in the frame (x0, y0), raw px."""
    crop: NDArray[np.uint8]
    """The frame's crop."""
    image: NDArray[np.uint8]
    """The reference warped into the crop."""
    inside: NDArray[np.uint8]
    """255 where the crop holds the reference."""
    mx: NDArray[np.float32]
    """Reference x of every crop pixel."""
    my: NDArray[np.float32]
    """Reference y of every crop pixel."""


def outline_raw(ctx: Context, ref: PreparedReference, h: Array) -> Array:
    """The reference's outline in raw frame pixels, where ``h`` (``ref_from_undistorted``) puts
    it (NaN where the lens does not see it)."""
    return raw_of(ctx, h, ref.outline)


def seen_raw(ctx: Context, ref: PreparedReference, h: Array) -> Array:
    """Raw frame points that bound what is seen of the reference where ``h`` puts it: its
    outline, and, where part of the outline is out of the lens's sight (a picture seen
    from close by, reaching past the view's horizon), the points of the frame's border
    that see the picture, so that a box around them holds all of it that is in view."""
    raw = outline_raw(ctx, ref, h)
    seen = np.isfinite(raw).all(axis=1)
    if seen.all() or not seen.any():
        return raw
    return np.vstack([raw[seen], border_on(ctx, ref, h)])


def border_on(ctx: Context, ref: PreparedReference, h: Array) -> Array:
    """The points of the frame's border, every ``lattice.step`` px, whose rays meet the
    reference (within its region) where ``h`` puts it, in front of the camera."""
    border, rays = ctx.lattice.border()
    on_ref = (rays @ ctx.p.T) @ h.T  # homogeneous reference points
    front = np.sign(np.median((np.column_stack([ref.outline, np.ones(len(ref.outline))])
                               @ np.linalg.inv(h).T)[:, 2]))
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = on_ref[:, :2] / on_ref[:, 2:3]
    lo, hi = ref.region.min(axis=0), ref.region.max(axis=0)
    hit = (np.sign(on_ref[:, 2]) == front) & np.all((xy >= lo) & (xy <= hi), axis=1)
    return border[hit]


def raw_of(ctx: Context, h: Array, ref_xy: Array) -> Array:
    """Raw frame pixels of reference points ``ref_xy`` (N, 2) where ``h`` places them.

    A picture seen from close by may reach past the undistorted view's horizon (more than
    90 degrees off its axis, where a fisheye still sees it): its points there lie behind
    the pinhole plane, and dividing by their negative depth would put them on the far
    side of the view.  Where the points fall on both sides, each is projected along its
    ray instead (the side most of them lie on taken as in front); NaN where the lens
    does not see it."""
    hom = np.column_stack([ref_xy, np.ones(len(ref_xy))]) @ np.linalg.inv(h).T
    w = hom[:, 2]
    ahead, behind = int(np.count_nonzero(w > 0)), int(np.count_nonzero(w < 0))
    if not (ahead and behind):
        return ctx.camera.raw_from_undistorted(apply(np.linalg.inv(h), ref_xy), ctx.p)
    rays = (1.0 if ahead >= behind else -1.0) * hom @ np.linalg.inv(ctx.p).T
    return ctx.camera.raw_from_rays(rays)


def region_box(ctx: Context, ref: PreparedReference, h: Array, pad: float) -> tuple[int, int, int,
               int] | None:
    """The raw frame box (x0, y0, x1, y1) around the reference where ``h`` puts it, widened by
    ``pad`` of its size on every side and cut to the frame; None where less than 16 px of it
    is in view."""
    raw = seen_raw(ctx, ref, h)
    raw = raw[np.isfinite(raw).all(axis=1)]
    if len(raw) < 3:
        return None
    lo, hi = raw.min(axis=0), raw.max(axis=0)
    margin = (hi - lo) * pad
    x0, y0 = np.maximum(np.floor(lo - margin), 0).astype(int)
    x1 = int(min(np.ceil(hi[0] + margin[0]), ctx.camera.width))
    y1 = int(min(np.ceil(hi[1] + margin[1]), ctx.camera.height))
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    return x0, y0, x1, y1


def region_seen(ref: PreparedReference, h: Array) -> Array:
    """Where ``h`` (``ref_from_undistorted``) puts the corners of the reference's region
    in the frame (undistorted px)."""
    return apply(np.linalg.inv(h), ref.region)


def disagreement(ctx: Context, ref: PreparedReference, h: Array, other: Array) -> float:
    """How far apart two homographies put the reference's corners in the frame
    (undistorted px at 1280)."""
    return float(np.abs(region_seen(ref, h) - region_seen(ref, other)).max()) / ctx.px


def crop_box(ctx: Context, pts: NDArray[np.floating], margin: float) -> tuple[int, int, int, int]:
    """Bounding box of points plus ``margin`` (and the flow's reach), in the frame."""
    reach = margin * 2 ** ctx.cfg.lk_levels / 2
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
    x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
    x1 = min(ctx.camera.width, int(np.ceil(hi[0])) + 1)
    y1 = min(ctx.camera.height, int(np.ceil(hi[1])) + 1)
    return x0, y0, x1, y1


def box_around(xy: Array, half: float, width: int, height: int) -> tuple[int, int, int, int] | None:
    """The box of ``half`` px each side of ``xy`` within a width x height frame
    (x0, y0, x1, y1), or None where less than 32 px of it is left either way."""
    x0, y0 = int(max(0, xy[0] - half)), int(max(0, xy[1] - half))
    x1, y1 = int(min(width, xy[0] + half)), int(min(height, xy[1] + half))
    return None if x1 - x0 < 32 or y1 - y0 < 32 else (x0, y0, x1, y1)


def from_corners(src: Array, dst: Array) -> Array:
    """The homography taking four points ``src`` to ``dst``, normalized."""
    h = cv2.getPerspectiveTransform(np.asarray(src, np.float32), np.asarray(dst, np.float32))
    return h / h[2, 2]


def moved_by(ctx: Context, ref: PreparedReference, h: Array, affine: Array) -> Array | None:
    """``ref_from_undistorted`` of the reference moved in the raw frame by the 2 x 3
    ``affine`` map; None where its outline leaves the lens's reach."""
    raw = outline_raw(ctx, ref, h)
    moved = raw @ affine[:, :2].T + affine[:, 2]
    und = ctx.camera.undistorted_from_raw(moved, ctx.p)
    ok = np.isfinite(und).all(axis=1)
    if ok.sum() < 4:
        return None
    out, _ = cv2.findHomography(und[ok], ref.outline[ok], 0)
    return None if out is None else out / out[2, 2]


def ref_maps(ctx: Context, h: Array, x0: int, y0: int, x1: int, y1: int,
             size: tuple[int, int] | None = None) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Reference pixel of every raw pixel of a crop, interpolated from the lattice's
    nodes around it (every ``lattice.step``-th pixel of the frame; the map is smooth), so
    that crops anywhere share the nodes' undistortion.  With ``size`` (width, height),
    of the crop's pixels reduced to that size instead (pixel centres at the centres of
    the crop's blocks, as :func:`~gazemap.tracking.pixels.reduced` has them)."""
    step = ctx.lattice.step
    ww, hh = size if size is not None else (x1 - x0, y1 - y0)
    # reduced pixel u is crop pixel (u + 0.5) * (x1 - x0) / ww - 0.5, at lattice
    # coordinate (x0 + that) / step - i0
    i0, j0 = x0 // step, y0 // step
    xs = (np.arange(ww, dtype=np.float64) + 0.5) * ((x1 - x0) / ww) - 0.5
    ys = (np.arange(hh, dtype=np.float64) + 0.5) * ((y1 - y0) / hh) - 0.5
    mxg, myg = np.meshgrid(((x0 + xs - i0 * step) / step).astype(np.float32),
                           ((y0 + ys - j0 * step) / step).astype(np.float32))
    return ref_maps_at(ctx, h, i0, j0, mxg, myg)


def ref_maps_at(ctx: Context, h: Array, i0: int, j0: int, gx: NDArray[np.float32],
                gy: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Reference pixels (maps of the shape of ``gx``) of the raw pixels at lattice
    coordinates ``gx``, ``gy`` from node (``i0``, ``j0``) (raw px / ``lattice.step``, all
    non-negative), interpolated from the nodes."""
    nx, ny = int(gx.max()) + 2, int(gy.max()) + 2
    ref = apply(h, ctx.lattice.grid(i0, j0, nx, ny).reshape(-1, 2))
    ref = np.nan_to_num(ref, nan=-1e4).reshape(ny, nx, 2).astype(np.float32)
    mx = cv2.remap(ref[..., 0], gx, gy, cv2.INTER_LINEAR)
    my = cv2.remap(ref[..., 1], gx, gy, cv2.INTER_LINEAR)
    return mx, my


def warp_points(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8], pts: Array,
                half: int) -> tuple[Warped, Array | None] | None:
    """The reference warped in by ``h`` where points ``pts`` (N, 2, raw px) can see it:
    over the crop around it (:func:`warp_reference`), or, where that holds more pixels,
    over squares of ``half`` px each side of each point, laid side by side in a mosaic,
    the frame's same squares beside them (:func:`warp_at_points`), so that the cost is
    bounded by the points, not the reference's size in view; with the offsets (N, 2)
    from the mosaic's pixels to the raw frame's at each point (None for the crop: its
    origin is the offset; the whole None where too little of the reference is in view)."""
    box = _crop_around(ctx, ref, h)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    if (x1 - x0) * (y1 - y0) <= len(pts) * (2 * half + 1) ** 2:
        full = _full_view(ctx, ref, h, gray, box)
        return None if full is None else (full, None)
    return warp_at_points(ctx, ref, h, gray, pts, half)


def warp_at_points(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8], pts: Array,
                   half: int) -> tuple[Warped, Array]:
    """The frame's squares of ``half`` px each side of each point ``pts`` (N, 2, raw px;
    centred on its nearest pixel), laid side by side (rows of ceil(sqrt(N))), as the
    crop of a :class:`Warped` with the reference warped into each square by ``h``, and
    the offsets (N, 2) from the mosaic's pixels to the raw frame's at each point.  The
    mask is 0 where a square reaches past the frame."""
    n, side = len(pts), 2 * half + 1
    cols = int(np.ceil(np.sqrt(n)))
    rows = -(-n // cols)
    corner = np.round(pts) - half  # each square's top left, raw px
    corner = np.vstack([corner, np.repeat(corner[-1:], rows * cols - n, axis=0)])  # past the last: the last
    slot = np.arange(n)
    offsets = corner[:n] - np.column_stack([slot % cols, slot // cols]) * side
    u = np.arange(side, dtype=np.float32)
    grid = corner.astype(np.float32).reshape(rows, 1, cols, 1, 2)
    rx = np.broadcast_to(grid[..., 0] + u, (rows, side, cols, side)).reshape(rows * side, cols * side)
    ry = np.broadcast_to(grid[..., 1] + u[:, None, None], (rows, side, cols, side))
    ry = ry.reshape(rows * side, cols * side)
    crop = cv2.remap(gray, rx, ry, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    step = ctx.lattice.step
    i0, j0 = int(corner[:, 0].min()) // step, int(corner[:, 1].min()) // step
    mx, my = ref_maps_at(ctx, h, i0, j0, (rx - np.float32(i0 * step)) / np.float32(step),
                         (ry - np.float32(j0 * step)) / np.float32(step))
    view = _warped(ctx, ref, (0, 0), crop, mx, my, ctx.cfg.view_erode_px, 0.0)
    assert view is not None  # no least count of pixels asked for
    if (corner < 0).any() or (corner + side > [ctx.camera.width, ctx.camera.height]).any():
        view.inside[(rx < 0) | (ry < 0) | (rx > ctx.camera.width - 1) | (ry > ctx.camera.height - 1)] = 0
    return view, offsets


def warp_reference(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8]) -> Warped | None:
    """The reference warped into the frame by ``h``, over the crop of ``gray`` around
    its outline: the crop's origin (x0, y0), the crop, the warped image, the mask of
    where it holds the reference, and the reference coordinates of every crop pixel
    (None where too little of it is in view)."""
    box = _crop_around(ctx, ref, h)
    return None if box is None else _full_view(ctx, ref, h, gray, box)


def warp_reduced(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8],
                 max_px: int) -> tuple[Warped, Array | None] | None:
    """:func:`warp_reference` on at most ``max_px`` pixels: a larger crop reduced (area
    averaging), the reference sampled from its pyramid straight at the reduced pixels,
    so that the cost does not grow with the reference's size in view; with
    ``small_from_crop``, the homography from the crop's pixels to the reduced ones
    (None where the crop was small enough)."""
    box = _crop_around(ctx, ref, h)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    scale = work_scale((y1 - y0, x1 - x0), max_px)
    if scale >= 1.0:
        full = _full_view(ctx, ref, h, gray, box)
        return None if full is None else (full, None)
    size = (max(1, int((x1 - x0) * scale)), max(1, int((y1 - y0) * scale)))
    sx, sy = size[0] / (x1 - x0), size[1] / (y1 - y0)
    mx, my = ref_maps(ctx, h, x0, y0, x1, y1, size)
    crop = cv2.resize(gray[y0:y1, x0:x1], size, interpolation=cv2.INTER_AREA)
    side = max(3, round(ctx.cfg.view_erode_px * scale))
    view = _warped(ctx, ref, (x0, y0), crop, mx, my, side, sx * sy)
    return None if view is None else (view, small_from(sx, sy))


def _full_view(ctx: Context, ref: PreparedReference, h: Array, gray: NDArray[np.uint8],
               box: tuple[int, int, int, int]) -> Warped | None:
    """The reference warped into the crop ``box`` of ``gray`` at full size."""
    x0, y0, x1, y1 = box
    mx, my = ref_maps(ctx, h, x0, y0, x1, y1)
    return _warped(ctx, ref, (x0, y0), gray[y0:y1, x0:x1], mx, my, ctx.cfg.view_erode_px, 1.0)


def _crop_around(ctx: Context, ref: PreparedReference, h: Array) -> tuple[int, int, int, int] | None:
    """The crop box (x0, y0, x1, y1) around the reference's part in view by ``h``, None
    where too little of it is."""
    raw = seen_raw(ctx, ref, h)
    ok = np.isfinite(raw).all(axis=1)
    if ok.sum() < 3:
        return None
    x0, y0, x1, y1 = crop_box(ctx, raw[ok], margin=0.0)
    if x1 - x0 < ctx.cfg.min_crop_px or y1 - y0 < ctx.cfg.min_crop_px:
        return None
    return x0, y0, x1, y1


def _warped(ctx: Context, ref: PreparedReference, origin: tuple[int, int], crop: NDArray[np.uint8],
            mx: NDArray[np.float32], my: NDArray[np.float32], side: int, area: float) -> Warped | None:
    """The reference sampled at maps ``mx``, ``my`` from the level of its pyramid nearest
    their pixel spacing, its mask eroded by a ``side`` square; None where that holds
    fewer than ``min_view_pixels`` (times ``area``, the pixels' share of a crop pixel)."""
    step = np.hypot(np.diff(mx[mx.shape[0] // 2]), np.diff(my[my.shape[0] // 2]))
    level = int(np.clip(np.floor(np.log2(max(float(np.nanmedian(step)), 1.0))), 0,
                        len(ref.pyramid) - 1))
    f = 2.0**level  # pyrDown keeps every other pixel: level pixel i is pixel i * f
    warped = cv2.remap(ref.pyramid[level], (mx / f).astype(np.float32), (my / f).astype(np.float32),
                       cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    w, hh = ref.reference.size
    inside = ((mx > 1) & (mx < w - 2) & (my > 1) & (my < hh - 2)).astype(np.uint8) * 255
    if ref.reference.mask is not None:  # a keyframe's plane: only its own region
        outside = cv2.remap(ref.reference.mask, mx, my, cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0) == 0
        inside[outside] = 0
    inside = cv2.erode(inside, np.ones((side, side), np.uint8))
    if np.count_nonzero(inside) < ctx.cfg.min_view_pixels * area:
        return None
    return Warped(origin, crop, warped, inside, mx, my)


def validated(ctx: Context, est: Estimate, ref: PreparedReference, seen: Array | None = None) -> Estimate:
    """``est``, or a failed estimate saying why its outline cannot be a view of the
    reference; ``seen``: the reference points it rests on (see :func:`plausible`)."""
    assert est.h is not None
    try:
        frame_from_ref = np.linalg.inv(est.h)
    except np.linalg.LinAlgError:
        return Estimate(None, est.inliers, est.matches, "singular")
    why = plausible(frame_from_ref, ref.reference.size, ctx.camera.width * ctx.p[0, 0]
                    / ctx.camera.camera_matrix[0, 0], ctx.cfg.min_side_px / 1280.0, ctx.cfg.max_anisotropy,
                    ref.region, seen)
    return Estimate(None, est.inliers, est.matches, why) if why else est
