"""The settings of a mapping (:class:`MapConfig`), each with its unit."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from ..errors import ConfigError
from ..recording import LOW_CONFIDENCE
from ..tracking.config import TrackerConfig
from .occlusion import OcclusionConfig
from .timeline import CUBIC_REACH

__all__ = ["MapConfig", "keyed_settings", "NOT_KEYED"]


@dataclass(frozen=True)
class MapConfig:
    """The settings of a mapping, each with its unit: the tracker's and the occlusion check's,
    the confidence below which samples are not mapped, and how outputs are assembled."""
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    low_confidence: float = LOW_CONFIDENCE
    """Samples below this confidence are reported, not mapped (0..1)."""
    balance: float = 1.0
    """Undistorted pinhole view as in the thesis (R = I, balance 1, same size)."""
    cubic_reach: float = CUBIC_REACH
    """Where the cubic through the reference's corners in four frames does not outline a
    view (their corners straddle a frame's horizon, or the cubic's outline is not convex),
    a gaze sample is placed on the cubic through its positions in the four frames only
    where all four put it within this many times the reference's size of the reference;
    elsewhere on the straight line between its two frames (see ``near_reference``) (reference sizes)."""
    occlusion_check: str = "auto"
    """``auto``: a sample whose surroundings in the frame do not match the reference is
    reported occluded; ``off``: never (a reference showing changing content, a screen).
    Applied as the outputs are assembled, so it is not part of the cache key."""
    changing_share: float = 0.5
    """An AOI is suggested to show changing content where at least this share of its
    occluded samples came while its reference was registered firmly (``changing_firm``);
    a person in front takes points from view (share)."""
    changing_firm: float = 0.8
    """Registered firmly: with at least this share of the inliers of the reference's
    median located frame.  The tracked points' count falls between anchor frames by a
    fifth and more on a screen no one stands in front of, so the median itself split its
    frames in half by where they fell between them; where a person stood in front, 0 to
    10 % of the occluded samples came at this share or more (share)."""
    changing_occluded: float = 0.25
    """... and at least this share of its samples (and 10) were called occluded (share)."""
    workers: int = 0
    """Threads that compute chunks at once; 0: one per CPU core, at most 4 (count).  The
    results do not depend on it (nor on the cache key): each chunk is computed alike."""
    keyframe_margin: float = 0.04
    """Keyframe mode: each ROI's plane also takes this share of the ROI's size on every
    side, for the ROI's own border (the edge of a picture against its frame) (share).
    Wider margins take in the frame and the wall, alike around every picture of a
    gallery, so that one picture's plane may be registered onto another."""

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ConfigError(f"workers must be 0 (one per core) or more, got {self.workers}")
        if self.occlusion_check not in ("auto", "off"):
            raise ConfigError(f"occlusion_check must be auto or off, not {self.occlusion_check!r}")
        if self.cubic_reach < 0:
            raise ConfigError(f"cubic_reach must be 0 or more, got {self.cubic_reach}")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (for ``run.json`` and cache keys)."""
        return asdict(self)


NOT_KEYED = ("workers", "occlusion_check", "changing_share", "changing_occluded", "changing_firm")
"""MapConfig fields the per-frame results do not depend on (not in the cache key)."""


def keyed_settings(config: MapConfig) -> dict[str, Any]:
    """The settings the per-frame registrations depend on."""
    return {k: v for k, v in config.to_dict().items() if k not in NOT_KEYED}
