"""Pictures of a mapping: heatmaps, scanpaths, overlay videos, the HTML report."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..analysis import Analysis
from ..errors import ConfigError
from ..mapping.result import MappingResult
from ..ownership import owned_file
from .chain_video import write_chain_video
from .heatmap import (
    HeatmapConfig,
    density,
    fixation_density,
    render_heatmap,
    render_scanpath,
    sample_density,
)
from .report import report_html, write_report
from .video import write_reference_video, write_scene_video

__all__ = ["HeatmapConfig", "density", "sample_density", "fixation_density", "render_heatmap",
           "render_scanpath", "write_heatmaps", "aggregate_heatmap", "write_png", "report_html",
           "write_report", "write_scene_video", "write_reference_video", "write_chain_video"]


def write_png(image: np.ndarray, path: Path) -> Path:
    """Write ``image`` to ``path`` as PNG, through a temporary name."""
    with owned_file(Path(path), "viz", ".part.png") as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"could not write {path}")
    return Path(path)


def write_heatmaps(result: MappingResult, analysis: Analysis, out: Path,
                   config: HeatmapConfig = HeatmapConfig()) -> list[Path]:
    """Per reference: ``heatmap_samples.png``, ``heatmap_fixations.png``, ``scanpath.png``."""
    paths = []
    for ref in result.references:
        sigma = config.sigma(ref.size[0])
        folder = Path(out) / ref.name
        samples = sample_density(result.gaze, ref.name, ref.size, sigma)
        fixations = fixation_density(analysis.fixations, ref.name, ref.size, sigma)
        paths.append(write_png(render_heatmap(ref.image, samples, config), folder / "heatmap_samples.png"))
        paths.append(write_png(render_heatmap(ref.image, fixations, config),
                               folder / "heatmap_fixations.png"))
        paths.append(write_png(render_scanpath(ref.image, analysis.fixations, ref.name),
                               folder / "scanpath.png"))
    return paths


def aggregate_heatmap(results: list[tuple[MappingResult, Analysis | None]], reference: str,
                      config: HeatmapConfig = HeatmapConfig()) -> np.ndarray:
    """A heatmap of ``reference`` over several recordings: the sum of their densities
    (sample-based, or fixation-based where an analysis is given)."""
    ref_img, total = None, None
    for result, analysis in results:
        ref = next((r for r in result.references if r.name == reference), None)
        if ref is None:
            continue
        if ref_img is None:
            ref_img = ref.image
            total = np.zeros(ref.image.shape[:2])
        if ref.image.shape != ref_img.shape:
            raise ConfigError(f"reference {reference!r} differs in size between recordings")
        sigma = config.sigma(ref.size[0])
        assert total is not None  # set with ref_img
        total = total + (fixation_density(analysis.fixations, reference, ref.size, sigma)
                         if analysis is not None else
                         sample_density(result.gaze, reference, ref.size, sigma))
    if ref_img is None or total is None:
        raise ConfigError(f"no recording was mapped onto a reference named {reference!r}")
    return render_heatmap(ref_img, total, config)
