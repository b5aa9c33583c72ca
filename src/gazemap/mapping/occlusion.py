"""Is the gaze target hidden by something in front of the reference?

The image around the gaze point in the frame is compared with the reference warped
into the frame at the same place, by normalized cross-correlation (insensitive to
exposure changes and flashes).  Where the reference patch is flat, correlation means
nothing; there a textured frame patch (something in front) counts as hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import sample_points
from ..camera import CameraModel
from ..tracking.homography import apply

__all__ = ["OcclusionConfig", "ReferencePyramid", "patch_scores"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it


@dataclass(frozen=True)
class OcclusionConfig:
    radius: float = 0.025
    """Half-size of the compared patch, as share of the frame width (share); samples are
    weighted by a Gaussian of half that radius around the gaze point."""
    inner_share: float = 0.5
    """A second, smaller patch of this share of the radius must correlate too; the lower
    of the two scores counts, so a person covering the gaze point while the larger patch
    still shows the picture beside them is caught (share; 0 = larger patch only)."""
    inner_shift: float = 0.0025
    """Where the inner patch correlates below the threshold, its frame patch is also taken
    this far off the reference's in each direction (3 x 3 offsets) and the best counts: a
    slightly misregistered picture matches at one of them, something in front at none
    (share of the frame width; 0 = no offsets)."""
    grid: int = 15
    """Samples per patch side (count)."""
    threshold: float = 0.35
    """Correlation below which the target counts as hidden (NCC, -1..1)."""
    flat_ref_std: float = 4.0
    """Reference patches with less grey-level spread than this are flat (grey levels)."""
    busy_frame_std: float = 14.0
    """A frame patch over a flat reference with more spread than this is hidden (grey levels)."""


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
                 camera: CameraModel, p: Array, gaze_raw: Array,
                 config: OcclusionConfig = OcclusionConfig()) -> Array:
    """Similarity (N,) of frame and reference around each raw gaze point; 1 = same.

    The lower of the scores of a patch of ``radius`` and one of ``inner_share`` of it (the
    latter, where below the threshold, the best over frame patches ``inner_shift`` off)."""
    if len(gaze_raw) == 0:
        return np.zeros(0)
    r = config.radius * camera.width
    frame_f = frame.astype(np.float32)
    args = (frame_f, ref, ref_from_undistorted, camera, p)
    score = _scores_at(*args, gaze_raw, r, config)
    if config.inner_share <= 0:
        return score
    r_in = config.inner_share * r
    inner = _scores_at(*args, gaze_raw, r_in, config)
    d = config.inner_shift * camera.width
    if d > 0 and (low := np.nonzero(inner < config.threshold)[0]).size:
        # the centred place is scored again with the others: the reference's pyramid level
        # follows the scale of the samples scored together
        shifts = tuple((a, b) for a in (-d, 0.0, d) for b in (-d, 0.0, d))
        inner[low] = _scores_at(*args, gaze_raw[low], r_in, config, shifts)
    return np.minimum(score, inner)


def _scores_at(frame: NDArray[np.float32], ref: ReferencePyramid, ref_from_undistorted: Array,
               camera: CameraModel, p: Array, gaze_raw: Array, r: float, config: OcclusionConfig,
               frame_shifts: tuple[tuple[float, float], ...] = ((0.0, 0.0),)) -> Array:
    """Similarity (N,) of patches of half-size ``r`` frame pixels around each gaze point:
    the best over the frame's patch taken each of ``frame_shifts`` raw pixels off the
    reference's."""
    n = len(gaze_raw)
    g = np.linspace(-r, r, config.grid)
    off = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    raw = (gaze_raw[:, None, :] + off[None]).reshape(-1, 2)
    ref_xy = apply(ref_from_undistorted, camera.undistorted_from_raw(raw, p))
    step = np.linalg.norm(ref_xy.reshape(n, config.grid, config.grid, 2)[:, :, 1:]
                          - ref_xy.reshape(n, config.grid, config.grid, 2)[:, :, :-1], axis=-1)
    scale = float(np.nanmedian(step)) / (g[1] - g[0]) if np.isfinite(step).any() else 1.0
    ref_vals = ref.sample(np.nan_to_num(ref_xy, nan=-1e4), scale).reshape(n, -1)
    weight = np.exp(-0.5 * (off ** 2).sum(axis=1) / (0.5 * r) ** 2)
    best = np.full(n, -np.inf)
    for shift in frame_shifts:
        at = raw + np.asarray(shift)
        frame_vals = sample_points(frame, at[:, 0], at[:, 1], border=np.nan).reshape(n, -1)
        best = np.maximum(best, [_similarity(a, b, weight, config)
                                 for a, b in zip(frame_vals, ref_vals, strict=True)])
    return best


def _similarity(a: NDArray[np.float32], b: NDArray[np.float32], weight: Array,
                config: OcclusionConfig) -> float:
    """Correlation of two patches, weighted towards the gaze point at their centre."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 0.3 * len(a):
        return 1.0  # too little of the patch on both images to judge
    w = weight[ok] / weight[ok].sum()
    a, b = a[ok], b[ok]
    a, b = a - (w * a).sum(), b - (w * b).sum()
    sa, sb = float(np.sqrt((w * a * a).sum())), float(np.sqrt((w * b * b).sum()))
    if sb < config.flat_ref_std:
        return 0.0 if sa > config.busy_frame_std else 1.0
    if sa < 1e-3:
        return 0.0
    return float((w * a * b).sum() / (sa * sb))
