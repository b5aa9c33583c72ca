"""Heatmaps and scanpaths over a reference image.

A heatmap is a density in reference pixels: each gaze sample (sample-based) or each
fixation (fixation-based) adds its duration in seconds at its reference position, and
the sum is smoothed with a Gaussian kernel of standard deviation ``sigma_px`` reference
pixels (default: 2 % of the reference width, about a degree of visual angle for a
painting that fills half of a 90-degree scene camera).  Aggregating recordings sums
their densities, so each recording weighs by the time spent on the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

__all__ = ["HeatmapConfig", "density", "sample_density", "fixation_density", "render_heatmap",
           "render_scanpath"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class HeatmapConfig:
    """The settings of heatmaps: the spread of each sample's mark and the overlay's opacity."""
    sigma_px: float | None = None
    """Gaussian standard deviation in reference pixels (None: 2 % of the width)."""
    alpha: float = 0.6
    """Opacity of the colour overlay where the density peaks (0..1)."""

    def sigma(self, width: int) -> float:
        """The Gaussian's standard deviation on a reference ``width`` px wide (px)."""
        return float(self.sigma_px) if self.sigma_px else max(1.0, 0.02 * width)


def density(xy: Array, weights: Array, size: tuple[int, int], sigma: float) -> Array:
    """Weights accumulated at the nearest pixel of each point, smoothed by a normalized
    Gaussian (so the total is kept for points well inside); points outside are dropped."""
    w, h = size
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    weights = np.asarray(weights, np.float64).ravel()
    px = np.round(np.where(np.isfinite(xy), xy, -1.0))
    ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    ix = px[ok].astype(np.int64)
    grid = np.zeros((h, w), np.float64)
    np.add.at(grid, (ix[:, 1], ix[:, 0]), weights[ok])
    k = int(2 * np.ceil(3 * sigma) + 1)
    return cv2.GaussianBlur(grid, (k, k), sigma, borderType=cv2.BORDER_CONSTANT)


def _durations(t: Array) -> Array:
    """Each sample's share of time: the step to the next sample (the median step last),
    capped at three median steps so that gaps add nothing."""
    if len(t) < 2:
        return np.zeros(len(t))
    d = np.diff(t)
    step = float(np.median(d[d > 0])) if np.any(d > 0) else 0.0
    return np.minimum(np.append(d, step), 3 * step)


def sample_density(gaze: pd.DataFrame, reference: str, size: tuple[int, int], sigma: float) -> Array:
    """Density of the mapped samples on ``reference`` (seconds per pixel, smoothed)."""
    t = gaze["timestamp"].to_numpy(np.float64)
    dur = _durations(t)
    m = ((gaze["status"] == "mapped") & (gaze["reference"] == reference)).to_numpy()
    return density(gaze[["ref_x", "ref_y"]].to_numpy(np.float64)[m], dur[m], size, sigma)


def fixation_density(fixations: pd.DataFrame, reference: str, size: tuple[int, int],
                     sigma: float) -> Array:
    """Density of the fixations on ``reference`` (an image of ``size``), each weighed by its
    duration, spread by a Gaussian of ``sigma`` px."""
    f = fixations[fixations["reference"] == reference]
    return density(f[["ref_x", "ref_y"]].to_numpy(np.float64), f["duration"].to_numpy(np.float64),
                   size, sigma)


def render_heatmap(image: Image, dens: Array, config: HeatmapConfig = HeatmapConfig()) -> Image:
    """The reference in gray with the density as a colour overlay (jet), opacity rising
    with the density; zero density leaves the image unchanged."""
    gray = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    peak = float(dens.max()) if dens.size else 0.0
    if peak <= 0:
        return gray
    norm = dens / peak
    colour = cv2.applyColorMap(np.round(norm * 255).astype(np.uint8), cv2.COLORMAP_JET)
    a = (config.alpha * np.sqrt(norm))[..., None]
    return np.round(gray * (1 - a) + colour * a).astype(np.uint8)


def render_scanpath(image: Image, fixations: pd.DataFrame, reference: str) -> Image:
    """Fixations on the reference in order: circles with area proportional to duration,
    numbered, joined by lines."""
    out = image.copy()
    f = fixations[(fixations["reference"] == reference)].dropna(subset=["ref_x", "ref_y"])
    pts = np.round(f[["ref_x", "ref_y"]].to_numpy()).astype(np.int32)
    scale = max(image.shape[:2]) / 600
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        cv2.line(out, tuple(map(int, a)), tuple(map(int, b)), (255, 200, 0), max(1, int(2 * scale)),
                 cv2.LINE_AA)
    radii = [max(3, int(scale * 30 * np.sqrt(max(dur, 0.0)))) for dur in f["duration"].to_numpy()]
    for p, r in zip(pts, radii, strict=True):
        overlay = out.copy()
        cv2.circle(overlay, tuple(map(int, p)), r, (0, 160, 255), -1, cv2.LINE_AA)
        out = cv2.addWeighted(overlay, 0.5, out, 0.5, 0)
        cv2.circle(out, tuple(map(int, p)), r, (0, 80, 200), max(1, int(scale)), cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []
    for k, (p, r) in enumerate(zip(pts, radii, strict=True)):  # numbers last, over every circle
        draw_number(out, str(k + 1), (int(p[0]), int(p[1])), r, scale, placed)
    return out


def draw_number(img: Image, label: str, centre: tuple[int, int], r: int, scale: float,
            placed: list[tuple[int, int, int, int]]) -> None:
    """Write ``label`` at its fixation's circle: at the centre, or beside the circle where
    the centre would cover a number already written (fixations close together)."""
    font, size, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, max(1, int(scale))
    (w, h), _ = cv2.getTextSize(label, font, size, thick)
    x, y = centre
    spots = [(x - w // 2, y + h // 2), (x + r + 2, y + h // 2), (x - r - 2 - w, y + h // 2),
             (x - w // 2, y - r - 2), (x - w // 2, y + r + 2 + h)]
    for sx, sy in spots:
        box = (sx - 1, sy - h - 1, sx + w + 1, sy + 1)
        if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in placed):
            break
    else:
        sx, sy = spots[0]
        box = (sx - 1, sy - h - 1, sx + w + 1, sy + 1)
    placed.append(box)
    cv2.putText(img, label, (sx, sy), font, size, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, label, (sx, sy), font, size, (255, 255, 255), thick, cv2.LINE_AA)
