"""What a mapping gives: :class:`MappingResult`, and the names of its statuses."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from ..recording import LOW_CONFIDENCE
from ..references import Reference
from .aoi import AOI, hit_table

__all__ = ["MappingResult", "STATUSES", "TRACK_STATUS"]

STATUSES = ("mapped", "off_reference", "not_visible", "occluded", "low_confidence", "outside_video")
"""A gaze sample's status: on a located reference (``mapped``); off every reference while
one is located in the frame (``off_reference``); no reference located at its time
(``not_visible``); on a located reference behind something in front (``occluded``);
below ``MapConfig.low_confidence``; outside the mapped section or video."""
TRACK_STATUS = {0: "lost", 1: "registered", 2: "tracked", 3: "corrected", 4: "repeated"}
"""Per-frame status names; 3 and 4 are the chain method's (composed through nearby frames;
the previous transform repeated)."""


@dataclass
class MappingResult:
    """The content of a mapping output folder, as DataFrames."""

    gaze: pd.DataFrame
    per_reference: dict[str, pd.DataFrame]
    homographies: dict[str, pd.DataFrame]
    references: list[Reference]
    aois: list[AOI]
    run: dict[str, Any]
    scene_gaze: pd.DataFrame | None = None
    """The input gaze in raw scene pixels: timestamp, x, y, confidence (one row per sample)."""
    planes: dict[str, pd.DataFrame] = field(default_factory=dict)
    """Keyframe mode: per reference, the homographies of each of its planes (the table of
    ``homographies`` with a first column ``plane``, one row per plane and frame)."""
    aoi_hits: pd.DataFrame | None = None
    """Every AOI's hits (:func:`~gazemap.mapping.aoi.hit_table`), as read from an output
    folder; None: computed from ``gaze`` and ``aois`` where asked for (:meth:`hits`)."""

    @property
    def low_confidence(self) -> float:
        """The confidence below which the mapping reported samples, not mapped
        (``MapConfig.low_confidence`` of its run; the default for records without it)."""
        return float(self.run.get("config", {}).get("low_confidence", LOW_CONFIDENCE))

    def hits(self) -> pd.DataFrame:
        """Every AOI's hits: one row per mapped sample and AOI it lies in."""
        return self.aoi_hits if self.aoi_hits is not None else hit_table(self.aois, self.gaze)
