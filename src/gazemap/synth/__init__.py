"""Synthetic recordings with exact truth: ``gazemap synth`` and :func:`synthesize`.

A head-mounted fisheye camera (default: the thesis's calibration) is moved through a
gallery by :mod:`.motion`; frames are ray cast by :mod:`.render`; gaze is generated at
its own rate with the pose at each sample's time.  The output folder is a native
recording plus::

    references/<painting>.png     each painting, as a reference image
    truth/gaze.csv                per gaze sample: the AOI hit by the observed gaze ray
    truth/annotations.csv         aoi,start,end: intervals on each painting (as annotated by hand)
    truth/frames.csv              per frame and painting: visible share and area
    truth/poses.csv               camera pose at every frame and gaze sample
    truth/keyframe_aois.json      a keyframe and the raw-pixel corners of its paintings
    truth/scene.json              the scene: room, paintings' world corners, people
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .scenes import scene_names

__all__ = ["SynthOptions", "synthesize", "scene_names"]


@dataclass(frozen=True)
class SynthOptions:
    """Settings of a synthetic recording."""

    scene: str = "calm"
    seconds: float | None = None  # None: the scene's default (20 s; the walks 64 s)
    width: int = 0  # 0: the lens's own size (1280x720 for the default fisheye)
    height: int = 0
    seed: int = 0
    fps: float = 30.0
    gaze_rate: float = 120.0  # Hz
    start_time: float = 1000.0  # s, clock of the first frame
    exposure: float = 1 / 90  # s, shutter time (motion blur); indoor auto-exposure
    gaze_noise_deg: float = 0.15  # angular sd of gaze noise
    low_confidence_share: float = 0.02
    crf: int = 21  # H.264 quality
    lens: str = "fisheye"  # fisheye (the thesis's), pinhole, neon (1600x1200), invisible (1088x1080)


def synthesize(out: str | Path, options: SynthOptions = SynthOptions(),
               progress: Callable[[int, int], None] | None = None, force: bool = False) -> Path:
    """Render a synthetic recording into folder ``out`` (written atomically; a folder
    holding files gazemap did not write is refused unless ``force``)."""
    from .make import make_recording

    return make_recording(Path(out), options, progress, force)
