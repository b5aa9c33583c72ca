"""Is the gaze target hidden by something in front of the reference?

The image around the gaze point in the frame is compared with the reference warped
into the frame at the same place, by normalized cross-correlation (insensitive to
exposure changes and flashes).  Where the reference patch is flat, correlation means
nothing; there a textured frame patch (something in front) counts as hidden.

Near the outline of something in front, a patch holds both it and the picture, and its
correlation says little about which of the two the gaze point is on.  Where the scores
leave doubt, the patch is split by straight lines: where one side is explained by the
reference and the other is smooth (as a person's clothes and skin are, seen against a
picture's detail) far better than the reference explains the whole patch, the gaze point
is on whichever side it falls.

While the view moves, the frame is smeared by motion blur and its fine detail no longer
correlates with the sharp reference.  Where a patch scores low then, the reference is
smeared alike (averaged along the view's motion between frames) and scored again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import sample_points
from ..geometry import apply
from ..lattice import RawLattice
from ..tracking.config import TrackerConfig
from .aoi import AOI
from .levels import level_fit, off_level

__all__ = ["OcclusionConfig", "ReferencePyramid", "edge_sides", "patch_scores"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
_BLUR_SHARES = TrackerConfig().blur_shares


@dataclass(frozen=True)
class OcclusionConfig:
    """The settings of the occlusion check: how the frame around each gaze sample is compared
    with the reference there (:func:`patch_scores`), each with its unit (lengths in the
    view in px@1280, as :mod:`gazemap.tracking.config` says)."""
    radius_px: float = 32.0
    """Half-size of the compared patch (px@1280); samples are weighted by a Gaussian of
    half that radius around the gaze point."""
    inner_share: float = 0.5
    """A second, smaller patch of this share of the radius must correlate too; the lower
    of the two scores counts, so a person covering the gaze point while the larger patch
    still shows the picture beside them is caught (share; 0 = larger patch only)."""
    inner_trusted: float = 0.8
    """Where the smaller patch scores this or more, its score counts alone: the picture
    seen around the gaze point is not hidden by something in front further off, in the
    larger patch only, where no straight outline splits it (a gap between a person's
    head and shoulder; NCC, above 1 = always the lower of the two)."""
    inner_shift_px: float = 3.2
    """Where the inner patch correlates below the threshold, its frame patch is also taken
    this far off the reference's in each direction (3 x 3 offsets) and the best counts: a
    slightly misregistered picture matches at one of them, something in front at none
    (px@1280; 0 = no offsets)."""
    least_share: float = 0.25
    """Where both patches call the gaze point hidden, a third of this share of the radius
    is tried, and counts alone where it scores ``inner_trusted`` or more: something in
    front a few pixels off (share; 0 = none).  Smaller, it would match a person's coat by
    chance (docs/decisions.md)."""
    grid: int = 15
    """Samples per patch side (count)."""
    undistort_tol_px: float = 0.05
    """The patches' raw pixels are undistorted by bilinear interpolation on the job's
    lattice (:meth:`~gazemap.lattice.RawLattice.at`) where it errs by at most this, exactly
    elsewhere (px, of the undistorted view; the patches are compared at a pyramid level
    of the scale they are seen at, and a shift of 3 px is tried, so this is far below
    what the scores can tell)."""
    threshold: float = 0.35
    """Correlation below which the target counts as hidden (NCC, -1..1)."""
    flat_ref_std: float = 4.0
    """Reference patches with less grey-level spread than this are flat (grey levels)."""
    busy_frame_std: float = 14.0
    """A frame patch over a flat reference with more spread than this is hidden (grey levels)."""
    level_ratio: float = 1.5
    """A frame patch over a flat reference is hidden where its mean lies beyond this factor
    of the level the reference predicts there, either way, and more than ``level_margin``
    plus ``level_spreads`` robust deviations of the fit off it: the frame's levels are
    fitted to the reference's over the whole picture in view (:func:`level_fit`), so a
    coat in front of a flat patch is told by its shade, while vignetting and uneven light
    widen the fit's deviation (ratio; 0 = no level check)."""
    level_margin: float = 8.0
    """See ``level_ratio`` (grey levels)."""
    level_spreads: float = 3.0
    """See ``level_ratio`` (robust standard deviations of the fit, count)."""
    edge_below: float = 0.8
    """Patches scoring below this are tried for an outline of something in front (NCC;
    -1 = never)."""
    edge_radius_px: float = 20.0
    """Half-size of the patch split by straight lines (px@1280; 0 = no split)."""
    edge_grid: int = 41
    """Samples per side of that patch (count); lines are one sample step apart."""
    edge_angles: int = 24
    """Directions of the lines, over the full turn (count)."""
    edge_min_side: float = 0.1
    """Each side of a line holds at least this share of the patch (share)."""
    edge_cost_share: float = 0.3
    """The split is taken where the residual of the reference fitted to the picture's side
    (positively correlated) plus the other side's variance is below this share of the
    residual of the reference fitted to the whole patch (share)."""
    blur_min: float = 0.7
    """A smeared reference's score counts only from this on (NCC).  Smearing smooths the
    reference, and something smooth in front (a person's coat) correlates with a smoothed
    picture more easily than with a sharp one; this lies between the two."""
    blur_min_px: float = 1.5
    """Smears shorter than this are not tried (px@1280)."""


class ReferencePyramid:
    """Grey reference at halving resolutions, so patches are sampled without aliasing."""

    def __init__(self, gray: NDArray[np.uint8], levels: int = 6):
        self.levels = [gray.astype(np.float32)]
        for _ in range(levels - 1):
            if min(self.levels[-1].shape) < 16:
                break
            self.levels.append(cv2.pyrDown(self.levels[-1]))

    def sample(self, xy: Array, scale: float) -> NDArray[np.float32]:
        """Values at reference pixels ``xy`` (N, 2) seen at ``scale`` ref px per frame px."""
        level = int(np.clip(np.floor(np.log2(max(scale, 1.0))), 0, len(self.levels) - 1))
        f = 2.0**level  # pyrDown keeps every other pixel: level pixel i is pixel i * f
        pts = (xy / f).astype(np.float32)
        return sample_points(self.levels[level], pts[:, 0], pts[:, 1], border=np.nan)


def patch_scores(frame: NDArray[np.uint8], ref: ReferencePyramid, ref_from_undistorted: Array,
                 lattice: RawLattice, gaze_raw: Array,
                 config: OcclusionConfig = OcclusionConfig(), motion: Array | None = None,
                 blur_shares: tuple[float, ...] = _BLUR_SHARES) -> Array:
    """Similarity (N,) of frame and reference around each raw gaze point; 1 = same.

    The lower of the scores of a patch of ``radius_px`` and one of ``inner_share`` of it
    (the latter, where below the threshold, the best over frame patches ``inner_shift_px``
    off), or the latter alone where it reaches ``inner_trusted``; where that is below the
    threshold, one of ``least_share`` of it where it reaches ``inner_trusted``.
    Where that is below ``edge_below`` and an outline of something in front splits the
    patch around the gaze point, 1 if the gaze point is on the picture's side, else 0.
    With ``motion`` (the view's motion between frames, raw px, a vector), scores below the
    threshold are taken again with the reference smeared by each of ``blur_shares`` of it
    (the exposure as a share of the frame interval: ``TrackerConfig.blur_shares``, which
    the tracker's alignments of smeared frames take too; () = never); the best of those
    counts where it reaches ``blur_min``.  ``lattice``: the camera's undistortion of raw
    pixels into the view ``ref_from_undistorted`` starts from (the job's, shared)."""
    if len(gaze_raw) == 0:
        return np.zeros(0)
    args = (frame.astype(np.float32), ref, ref_from_undistorted, lattice, config.undistort_tol_px)
    levels = cache(lambda: level_fit(args[0], ref, ref_from_undistorted, lattice.camera, lattice.p)) \
        if config.level_ratio > 0 else None
    score = _scores(args, gaze_raw, config, None, levels)
    if motion is None or not (low := np.nonzero(score < config.threshold)[0]).size:
        return score
    smeared = np.full(len(low), -np.inf)
    for share in blur_shares:
        smear = share * np.asarray(motion, np.float64)
        if np.hypot(*smear) >= config.blur_min_px * (lattice.camera.width / 1280.0):
            smeared = np.maximum(smeared, _scores(args, gaze_raw[low], config, smear))
    score[low] = np.where(smeared >= config.blur_min, smeared, score[low])
    return score


_SMEAR_SAMPLES = 15
"""At most this many reference samples along a smear (count)."""

Levels = Callable[[], "tuple[float, float, float] | None"]
"""The frame's grey levels as a function of the reference's (:func:`level_fit`), fitted
when first asked for: only a flat reference patch needs them."""

_Args = tuple[NDArray[np.float32], "ReferencePyramid", Array, RawLattice, float]
"""The frame (float32), the reference's pyramid, ``ref_from_undistorted``, the lattice
that undistorts the patches' raw pixels and its tolerance (``undistort_tol_px``), as the
scoring functions take them."""


def _scores(args: _Args, gaze_raw: Array, config: OcclusionConfig, smear: Array | None,
            levels: Levels | None = None) -> Array:
    """:func:`patch_scores` without the second look through motion blur; with ``smear``
    (raw px, a vector) the reference smeared along it and no split along an outline;
    ``levels``: the frame's grey levels as a function of the reference's (:func:`level_fit`)."""
    camera = args[3].camera  # args: frame, reference pyramid, ref_from_undistorted, lattice, tol
    r = config.radius_px * (camera.width / 1280.0)
    score = _scores_at(*args, gaze_raw, r, config, smear=smear, levels=levels)
    if config.inner_share > 0:
        r_in = config.inner_share * r
        inner = _scores_at(*args, gaze_raw, r_in, config, smear=smear, levels=levels)
        d = config.inner_shift_px * (camera.width / 1280.0)
        if d > 0 and (low := np.nonzero(inner < config.threshold)[0]).size:
            # the centred place is scored again with the others: the reference's pyramid
            # level follows the scale of the samples scored together
            shifts = tuple((a, b) for a in (-d, 0.0, d) for b in (-d, 0.0, d))
            inner[low] = _scores_at(*args, gaze_raw[low], r_in, config, shifts, smear, levels)
        score = np.where(inner >= config.inner_trusted, inner, np.minimum(score, inner))
    if config.least_share > 0 and (low := np.nonzero(score < config.threshold)[0]).size:
        least = _scores_at(*args, gaze_raw[low], config.least_share * r, config, smear=smear, levels=levels)
        score[low] = np.where(least >= config.inner_trusted, least, score[low])
    if smear is not None:  # a smoothed picture beside a smooth coat splits too easily
        return score
    if config.edge_radius_px > 0 and (doubt := np.nonzero(score < config.edge_below)[0]).size:
        side = _edge_sides(*args, gaze_raw[doubt], config)
        split = np.isfinite(side)
        score[doubt[split]] = side[split]
    return score


def _scores_at(frame: NDArray[np.float32], ref: ReferencePyramid, ref_from_undistorted: Array,
               lattice: RawLattice, tol: float, gaze_raw: Array, r: float, config: OcclusionConfig,
               frame_shifts: tuple[tuple[float, float], ...] = ((0.0, 0.0),),
               smear: Array | None = None, levels: Levels | None = None) -> Array:
    """Similarity (N,) of patches of half-size ``r`` frame pixels around each gaze point:
    the best over the frame's patch taken each of ``frame_shifts`` raw pixels off the
    reference's, the reference smeared along ``smear`` (raw px; None = sharp).  A smeared
    reference's flat patches score -inf: smoothed flat, they tell nothing
    (:func:`_similarity`)."""
    n = len(gaze_raw)
    raw, off, ref_vals = _reference_patches(ref, ref_from_undistorted, lattice, tol, gaze_raw, r,
                                            config.grid, smear)
    weight = np.exp(-0.5 * (off ** 2).sum(axis=1) / (0.5 * r) ** 2)
    best = np.full(n, -np.inf)
    for shift in frame_shifts:
        at = raw + np.asarray(shift)
        frame_vals = sample_points(frame, at[:, 0], at[:, 1], border=np.nan).reshape(n, -1)
        best = np.maximum(best, [_similarity(a, b, weight, config, sharp=smear is None, levels=levels)
                                 for a, b in zip(frame_vals, ref_vals, strict=True)])
    return best


def _reference_patches(ref: ReferencePyramid, ref_from_undistorted: Array, lattice: RawLattice,
                       tol: float, gaze_raw: Array, r: float, grid: int,
                       smear: Array | None = None) -> tuple[Array, Array, Array]:
    """Raw pixels (N * grid**2, 2) of square patches of half-size ``r`` around each gaze
    point, their offsets (grid**2, 2) and the reference's values there (N, grid**2; NaN
    off the reference), from the pyramid level of the scale they are seen at; with
    ``smear`` (raw px, a vector), the mean of the values along it, centred on each pixel,
    one sample a pixel up to ``_SMEAR_SAMPLES`` (NaN where any falls off the reference)."""
    n = len(gaze_raw)
    g = np.linspace(-r, r, grid)
    off = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    raw = (gaze_raw[:, None, :] + off[None]).reshape(-1, 2)
    smear = np.zeros(2) if smear is None else smear
    count = min(_SMEAR_SAMPLES, int(np.ceil(np.hypot(*smear))) | 1)
    along = (np.arange(count) - (count - 1) / 2) / max(count - 1, 1)  # -0.5 .. 0.5; one: 0
    ref_xy = apply(ref_from_undistorted, lattice.at(np.concatenate([raw + t * smear for t in along]), tol))
    ref_xy = ref_xy.reshape(len(along), len(raw), 2)
    middle = ref_xy[len(along) // 2].reshape(n, grid, grid, 2)
    step = np.linalg.norm(middle[:, :, 1:] - middle[:, :, :-1], axis=-1)
    scale = float(np.nanmedian(step)) / (g[1] - g[0]) if np.isfinite(step).any() else 1.0
    vals = ref.sample(np.nan_to_num(ref_xy.reshape(-1, 2), nan=-1e4), scale).reshape(len(along), n, -1)
    return raw, off, vals.mean(axis=0)


def _edge_sides(frame: NDArray[np.float32], ref: ReferencePyramid, ref_from_undistorted: Array,
                lattice: RawLattice, tol: float, gaze_raw: Array, config: OcclusionConfig) -> Array:
    """``edge_sides`` of the patches of ``edge_radius_px`` around each gaze point."""
    r = config.edge_radius_px * (lattice.camera.width / 1280.0)
    raw, _, ref_vals = _reference_patches(ref, ref_from_undistorted, lattice, tol, gaze_raw, r,
                                          config.edge_grid)
    frame_vals = sample_points(frame, raw[:, 0], raw[:, 1], border=np.nan).reshape(len(gaze_raw), -1)
    return edge_sides(frame_vals, ref_vals, config)


def edge_sides(frame_vals: Array, ref_vals: Array, config: OcclusionConfig = OcclusionConfig()) -> Array:
    """Per patch (rows of ``edge_grid`` x ``edge_grid`` frame and reference values, NaN
    where unknown): 1 where a straight line splits it into a side the reference explains
    and a smooth side and its centre is on the former, 0 on the latter, NaN where no line
    splits it so (see ``OcclusionConfig.edge_cost_share``)."""
    beyond, centre_beyond = _half_planes(config.edge_grid, config.edge_angles, config.edge_min_side)
    n = len(frame_vals)
    ok = np.isfinite(frame_vals) & np.isfinite(ref_vals)
    moments = _moments(np.where(ok, frame_vals, 0.0), np.where(ok, ref_vals, 0.0)) * ok[..., None]
    total = moments.sum(axis=1)  # (N, 6)
    # every line's side sums of every patch at once: (L, P) @ (P, N * 6)
    far = (beyond @ moments.transpose(1, 0, 2).reshape(beyond.shape[1], -1)).reshape(len(beyond), n, 6)
    whole, _ = _fit(total)
    picture, positive = _fit((total[None] - far).reshape(-1, 6))
    cost = np.where(positive, picture + _spread(far.reshape(-1, 6)), np.inf).reshape(len(beyond), n)
    best = np.argmin(cost, axis=0)
    split = (cost[best, np.arange(n)] < config.edge_cost_share * whole) & (ok.mean(axis=1) >= 0.5)
    return np.where(split, np.where(centre_beyond[best], 0.0, 1.0), np.nan)


@lru_cache(maxsize=4)
def _half_planes(grid: int, angles: int, min_side: float) -> tuple[Array, NDArray[np.bool_]]:
    """For each straight line across a grid x grid patch (``angles`` directions, offsets one
    sample apart, each side at least ``min_side`` of it): the samples beyond it, as 1 and 0
    (L, grid**2), and whether the centre is beyond it (L,)."""
    g = np.arange(grid) - (grid - 1) / 2
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    beyond, centre = [], []
    for angle in np.arange(angles) * 2 * np.pi / angles:
        along = x * np.cos(angle) + y * np.sin(angle)
        for offset in g:
            side = along > offset
            if min_side <= side.mean() <= 1 - min_side:
                beyond.append(side)
                centre.append(offset < 0)
    return np.array(beyond, np.float64), np.array(centre)


def _moments(f: Array, b: Array) -> Array:
    """Per sample (..., 6): 1, f, b, f*f, b*b, f*b; sums over samples give a region's
    statistics."""
    return np.stack([np.ones_like(f), f, b, f * f, b * b, f * b], axis=-1)


def _fit(m: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Residual sum of squares of frame values regressed on the reference's, and whether
    they correlate positively, from summed moments (rows of 6)."""
    n = np.maximum(m[:, 0], 1.0)
    vf = _spread(m)
    vb = m[:, 4] - m[:, 2] ** 2 / n
    cov = m[:, 5] - m[:, 1] * m[:, 2] / n
    positive = (vb > 1e-6) & (cov > 0)
    explained = np.where(positive, cov ** 2 / np.maximum(vb, 1e-6), 0.0)
    return vf - np.minimum(explained, vf), positive


def _spread(m: Array) -> Array:
    """Sum of squared deviations of frame values from their mean, from summed moments."""
    return np.maximum(m[:, 3] - m[:, 1] ** 2 / np.maximum(m[:, 0], 1.0), 0.0)


def _similarity(a: NDArray[np.float32], b: NDArray[np.float32], weight: Array,
                config: OcclusionConfig, sharp: bool = True,
                levels: Levels | None = None) -> float:
    """Correlation of two patches (frame ``a``, reference ``b``), weighted towards the
    gaze point at their centre.  Where too little of the patch is on both images, or the
    reference patch is flat (``flat_ref_std``), the sharp reference's score is 1, or for
    a flat one 0 where the frame patch is busy (``busy_frame_std``) or off the level that
    ``levels`` (gain, offset) predict (``level_ratio``); a smeared reference's (not
    ``sharp``) is -inf: what it cannot judge must not pass as seen."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 0.3 * len(a):
        return 1.0 if sharp else -np.inf  # too little of the patch on both images to judge
    w = weight[ok] / weight[ok].sum()
    a, b = a[ok], b[ok]
    ma, mb = float((w * a).sum()), float((w * b).sum())
    a, b = a - ma, b - mb
    sa, sb = float(np.sqrt((w * a * a).sum())), float(np.sqrt((w * b * b).sum()))
    if sb < config.flat_ref_std:
        if not sharp:
            return -np.inf
        if sa > config.busy_frame_std:
            return 0.0
        fit = levels() if levels is not None else None
        off = fit is not None and off_level(ma, mb, fit, config.level_ratio, config.level_margin,
                                            config.level_spreads)
        return 0.0 if off else 1.0
    if sa < 1e-3:
        return 0.0
    return float((w * a * b).sum() / (sa * sb))


def firm_samples(names: list[str], chosen: NDArray[np.intp], inliers: dict[str, NDArray[np.int32]],
                 status: dict[str, NDArray[np.int8]], k_near: NDArray[np.intp],
                 lost: int, share: float) -> NDArray[np.bool_]:
    """Which samples' references (``chosen``: the index in ``names``, -1 none) were located
    at their frame (``k_near``) with at least ``share`` of the inliers of their median
    located frame (``status`` not ``lost``)."""
    firm = np.zeros(len(chosen), bool)
    for j, name in enumerate(names):
        m = chosen == j
        located = inliers[name][status[name] != lost]
        if m.any() and located.size:
            firm[m] = inliers[name][k_near[m]] >= share * np.median(located)
    return firm


def changing_content(aois: list[AOI], ref_name: NDArray[Any], ref_xy: Array, occluded: NDArray[np.bool_],
                     firm: NDArray[np.bool_], firm_share: float, occluded_share: float) -> list[str]:
    """Notes on AOIs at least ``occluded_share`` of whose samples (and 10) were called
    occluded, ``firm_share`` of those or more while their reference was firmly registered
    (:func:`firm_samples`): changing content (a screen) rather than something in front."""
    notes = []
    for a in (a for a in aois if not a.dynamic):
        on = (ref_name == a.reference) & AOI.inside(a.coords(ref_xy))
        hidden = on & occluded
        if hidden.sum() < max(10, occluded_share * on.sum()):
            continue
        share = float(firm[hidden].mean())
        if share >= firm_share:
            notes.append(f"AOI {a.name!r}: {hidden.sum() / on.sum():.0%} of its samples were called "
                         f"occluded, {share:.0%} of those while its reference was firmly registered; "
                         "if it shows changing content (a screen), map with --occlusion off or mark "
                         'it "dynamic": true in the AOIs file')
    return notes
