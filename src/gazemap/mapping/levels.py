"""The frame's grey levels against the reference's, for the occlusion check
(:mod:`gazemap.mapping.occlusion`): a flat part of the picture tells nothing by
correlation, but something in front of it of another shade is told by its level."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .._imaging import sample_points
from ..camera import CameraModel
from ..geometry import apply

if TYPE_CHECKING:
    from .occlusion import ReferencePyramid

__all__ = ["level_fit", "off_level"]

Array = NDArray[np.floating]


def off_level(frame_mean: float, ref_mean: float, levels: tuple[float, float, float], ratio: float,
              margin: float, spreads: float) -> bool:
    """Whether a frame patch's mean lies off the level ``levels`` (gain, offset, robust
    deviation) predict from the reference patch's: beyond ``ratio`` of it either way and
    more than ``margin`` plus ``spreads`` deviations (``OcclusionConfig.level_ratio``)."""
    gain, offset, spread = levels
    want = max(gain * ref_mean + offset, 1.0)
    far = abs(frame_mean - want) > margin + spreads * spread
    return bool(far and (frame_mean > want * ratio or frame_mean < want / ratio))


def level_fit(frame: NDArray[np.float32], ref: ReferencePyramid, ref_from_undistorted: Array,
              camera: CameraModel, p: Array, grid: int = 24) -> tuple[float, float, float] | None:
    """The frame's grey level as a linear function (gain, offset) of the reference's, fitted
    on a ``grid`` x ``grid`` lattice over the reference where it is in view (the
    reference's values from a level of its pyramid twice as coarse as seen, for tolerance
    of small misregistration), robustly: the line through two of the points that most
    points lie within 12 grey levels of (of 64 tried, gains 0.25-4), then fitted to
    those, so something in front, even of much of the picture, does not pull it; with
    the robust standard deviation of those points about it (grey levels).  None where too
    little is in view, the reference is flat there, or the gain is not positive."""
    hh, ww = ref.levels[0].shape
    gx, gy = np.meshgrid(np.linspace(0, ww - 1, grid), np.linspace(0, hh - 1, grid))
    ref_xy = np.column_stack([gx.ravel(), gy.ravel()])
    raw = camera.raw_from_undistorted(apply(np.linalg.inv(ref_from_undistorted), ref_xy), p)
    fh, fw = frame.shape[:2]
    seen = np.isfinite(raw).all(axis=1) & (raw >= 0).all(axis=1) & (raw[:, 0] < fw - 1) & (raw[:, 1] < fh - 1)
    if seen.sum() < 30:
        return None
    rows = raw.reshape(grid, grid, 2)
    step = np.nanmedian(np.linalg.norm(rows[:, 1:] - rows[:, :-1], axis=-1))  # frame px a node
    scale = (ww - 1) / (grid - 1) / max(float(step), 1e-6)  # reference px a frame px
    x = ref.sample(ref_xy[seen], 2.0 * scale).astype(np.float64)
    y = sample_points(frame, raw[seen, 0], raw[seen, 1], border=np.nan).astype(np.float64)
    fin = np.isfinite(x) & np.isfinite(y)
    x, y = x[fin], y[fin]
    if len(x) < 30 or x.std() < 4.0:  # grey levels: too flat for a gain
        return None
    # the line most points agree with (a coat in front may cover much of the picture)
    pairs = np.random.default_rng(0).integers(0, len(x), (64, 2))
    dx = x[pairs[:, 1]] - x[pairs[:, 0]]
    pairs, dx = pairs[np.abs(dx) > 8.0], dx[np.abs(dx) > 8.0]
    gains = (y[pairs[:, 1]] - y[pairs[:, 0]]) / dx if len(dx) else np.zeros(0)
    sane = (gains > 0.25) & (gains < 4.0)
    if not sane.any():
        return None
    gains, offsets = gains[sane], y[pairs[sane, 0]] - gains[sane] * x[pairs[sane, 0]]
    agree = (np.abs(y[None] - (gains[:, None] * x[None] + offsets[:, None])) <= 12.0).sum(axis=1)
    best = int(np.argmax(agree))
    keep = np.abs(y - (gains[best] * x + offsets[best])) <= 12.0
    gain, offset = np.polyfit(x[keep], y[keep], 1)
    spread = 1.4826 * float(np.median(np.abs(y[keep] - (gain * x[keep] + offset))))
    return (float(gain), float(offset), spread) if gain > 0 else None
