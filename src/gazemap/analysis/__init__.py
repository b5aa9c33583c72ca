"""Analysis of a mapping: fixations, AOI metrics, evaluation against annotations."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from ..camera import CameraModel
from ..mapping.clock import with_t
from ..mapping.result import MappingResult
from ..ownership import owned_file
from .evaluate import check_annotations, evaluate, read_annotations
from .fixations import FixationConfig, detect_fixations
from .metrics import MetricsConfig, aoi_metrics, visits

__all__ = ["AnalysisConfig", "Analysis", "analyze", "write_analysis", "evaluate", "check_annotations",
           "read_annotations", "FixationConfig", "MetricsConfig", "detect_fixations",
           "aoi_metrics", "visits", "camera_of"]


@dataclass(frozen=True)
class AnalysisConfig:
    """The settings of :func:`analyze`: fixation detection and AOI metrics."""
    fixations: FixationConfig = field(default_factory=FixationConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)


@dataclass
class Analysis:
    """What :func:`analyze` gives: the fixations (with their references and AOIs) and one row
    of metrics per AOI."""
    fixations: pd.DataFrame
    aoi_metrics: pd.DataFrame


def camera_of(result: MappingResult) -> CameraModel | None:
    """The scene camera a mapping was made with (from its run record), or None for a record
    without one."""
    data = result.run.get("camera")
    return CameraModel.from_dict(data) if data else None


def analyze(result: MappingResult, config: AnalysisConfig = AnalysisConfig()) -> Analysis:
    """Fixations (with their AOIs) and AOI metrics of a mapping."""
    if result.scene_gaze is None:
        raise ValueError("the mapping holds no scene gaze (written by an older gazemap?)")
    fixations = config.fixations
    if fixations.low_confidence is None:  # the mapping's threshold, as its statuses
        fixations = replace(fixations, low_confidence=result.low_confidence)
    fx = detect_fixations(result.scene_gaze, camera_of(result), result.gaze, fixations)
    start = result.run.get("first_frame_time")
    hom = next(iter(result.homographies.values()), None)
    if hom is not None and len(hom):
        start = float(hom["timestamp"].iloc[0])
    held = {a.name: {b.name for b in result.aois if b is not a and a.holds(b)} for a in result.aois}
    metrics = aoi_metrics(result.gaze, fx, [(a.name, a.reference) for a in result.aois], start,
                          config.metrics, result.hits(), held)
    return Analysis(fx, metrics)


def write_analysis(analysis: Analysis, out: Path, first_frame_time: float | None = None) -> list[Path]:
    """``fixations.csv`` and ``aoi_metrics.csv`` in ``out``, each written atomically; with
    ``first_frame_time``, fixations' ``onset`` and ``offset`` (the recording's clock) are
    each followed by their time from the first frame (``onset_t``, ``offset_t``)."""
    fixations = analysis.fixations if first_frame_time is None else with_t(
        analysis.fixations, first_frame_time, ("onset", "offset"))
    paths = []
    for name, df in (("fixations.csv", fixations), ("aoi_metrics.csv", analysis.aoi_metrics)):
        with owned_file(Path(out) / name, "analyze") as tmp:
            df.to_csv(tmp, index=False, float_format="%.6f")
        paths.append(Path(out) / name)
    return paths
