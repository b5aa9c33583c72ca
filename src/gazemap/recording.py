"""The recording model: scene video, frame times, gaze samples, camera, metadata.

Times are float64 seconds on one clock (the device's; the epoch is arbitrary).
Gaze positions are raw scene-video pixels, origin top-left, OpenCV pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .camera import CameraModel

__all__ = ["Gaze", "Recording", "Problem", "describe", "check_clock", "clock_shift", "LOW_CONFIDENCE"]

LOW_CONFIDENCE = 0.6
"""Confidence below which a sample counts as unreliable (Pupil Labs' guidance)."""
GAZE_RATE_HZ = (1.0, 2000.0)
"""Gaze rates outside this range (Hz) are implausible for an eye tracker: the times are
most likely in another unit than the one they were read in."""
GAZE_SPREAD_PX = 2.0
"""Gaze that stays within this many pixels in x and in y over a whole recording is most
likely normalized coordinates read as pixels (px)."""
CLOCK_MEET = 0.5
"""The gaze clock is taken not to meet the video's where less than this share of the
samples falls within the video and their time span covers less than this share of it
(share).  The second condition keeps a recording whose gaze runs on past a missing part of
its video (a Neon recording whose later parts' videos are missing) from counting."""

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it


@dataclass(frozen=True)
class Gaze:
    """Gaze samples.

    Attributes
    ----------
    timestamps : ndarray of shape (N,), seconds, non-decreasing
    xy : ndarray of shape (N, 2), raw scene pixels; NaN only where confidence is 0
    confidence : ndarray of shape (N,), 0..1
    """

    timestamps: Array
    xy: Array
    confidence: Array

    def __post_init__(self) -> None:
        t = np.asarray(self.timestamps, dtype=np.float64).ravel()
        xy = np.asarray(self.xy, dtype=np.float64).reshape(-1, 2)
        c = np.asarray(self.confidence, dtype=np.float64).ravel()
        object.__setattr__(self, "timestamps", t)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "confidence", c)
        if not (len(t) == len(xy) == len(c)):
            raise ValueError("gaze timestamps, positions and confidence differ in length")
        if not np.all(np.isfinite(t)):
            raise ValueError("gaze timestamps must be finite")
        if np.any(np.diff(t) < 0):
            raise ValueError("gaze timestamps must be in order")
        if np.any(~np.isfinite(xy).all(axis=1) & (c > 0)):
            raise ValueError("gaze positions may be NaN only where confidence is 0")

    def __len__(self) -> int:
        return len(self.timestamps)

    @classmethod
    def from_arrays(cls, t: Any, x: Any, y: Any, confidence: Any = None) -> Gaze:
        """Gaze from columns: times (s), raw scene x and y (px) and confidence (all 1 where not
        given)."""
        t = np.asarray(t, dtype=np.float64)
        conf = np.ones(len(t)) if confidence is None else confidence
        return cls(t, np.column_stack([x, y]), conf)


@dataclass(frozen=True)
class Recording:
    """One recording, as every reader produces it.

    Attributes
    ----------
    video_path : the scene video
    frame_times : ndarray of shape (F,), seconds, strictly increasing, one per frame
    gaze : the gaze samples
    camera : the scene camera model (its size is the video's)
    metadata : device, source format and anything else worth keeping
    """

    video_path: Path
    frame_times: Array
    gaze: Gaze
    camera: CameraModel
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ft = np.asarray(self.frame_times, dtype=np.float64).ravel()
        object.__setattr__(self, "frame_times", ft)
        object.__setattr__(self, "video_path", Path(self.video_path))
        if len(ft) == 0:
            raise ValueError("a recording needs at least one frame")
        if not np.all(np.isfinite(ft)) or np.any(np.diff(ft) <= 0):
            raise ValueError("frame times must be finite and strictly increasing")

    @property
    def frame_count(self) -> int:
        """The number of frames of the scene video."""
        return len(self.frame_times)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame plus one frame interval."""
        return float(self.frame_times[-1] - self.frame_times[0] + self.frame_interval)

    @property
    def frame_interval(self) -> float:
        """The median time between frames (s; 0 for a single frame)."""
        return float(np.median(np.diff(self.frame_times))) if self.frame_count > 1 else 0.0

    @property
    def frame_rate(self) -> float:
        """Frames per second, from the median frame interval (0 for a single frame)."""
        return 1.0 / self.frame_interval if self.frame_interval > 0 else 0.0

    @property
    def gaze_rate(self) -> float:
        """Gaze samples per second, from the median positive interval between samples."""
        dt = np.diff(self.gaze.timestamps)
        dt = dt[dt > 0]
        return 1.0 / float(np.median(dt)) if dt.size else 0.0

    @property
    def size(self) -> tuple[int, int]:
        """Width and height of the scene video (px)."""
        return self.camera.width, self.camera.height


@dataclass(frozen=True)
class Problem:
    """Something about a recording worth telling the user."""

    kind: str
    message: str


def _seconds(value: float) -> str:
    """Seconds to the millisecond, a tiny negative shown as 0.000, not -0.000."""
    text = f"{value:.3f}"
    return "0.000" if text == "-0.000" else text


def _gaps(times: Array, factor: float = 3.0) -> list[tuple[float, float]]:
    """(start, length) of intervals longer than ``factor`` times the median step."""
    if len(times) < 3:
        return []
    dt = np.diff(times)
    step = float(np.median(dt))
    idx = np.nonzero(dt > factor * step)[0]
    return [(float(times[i]), float(dt[i])) for i in idx]


def _gap_problems(rec: Recording) -> list[Problem]:
    out = []
    t0 = rec.frame_times[0]
    for what, times in (("frame", rec.frame_times), ("gaze", rec.gaze.timestamps)):
        gaps = _gaps(times)
        if gaps:
            longest = max(gaps, key=lambda g: g[1])
            out.append(Problem(f"{what}_gaps",
                               f"{len(gaps)} gap(s) in {what} times; longest {longest[1]:.3f} s "
                               f"at {_seconds(longest[0] - t0)} s from the first frame"))
    return out


def _coverage_problems(rec: Recording) -> list[Problem]:
    out = []
    g = rec.gaze
    if len(g) == 0:
        return [Problem("no_gaze", "the recording has no gaze samples")]
    w, h = rec.size
    x, y = g.xy[:, 0], g.xy[:, 1]
    valid = np.isfinite(x) & np.isfinite(y)
    outside = valid & ((x < -0.5) | (x > w - 0.5) | (y < -0.5) | (y > h - 0.5))
    if outside.any():
        out.append(Problem("gaze_outside_frame",
                           f"{outside.mean():.1%} of gaze samples lie outside the {w}x{h} frame"))
    before = g.timestamps < rec.frame_times[0]
    after = g.timestamps > rec.frame_times[-1] + rec.frame_interval
    if before.any() or after.any():
        early = (f" (from {_seconds(rec.frame_times[0] - g.timestamps[0])} s before it)"
                 if before.any() else "")
        late = (f" (up to {_seconds(g.timestamps[-1] - rec.frame_times[-1])} s after it)"
                if after.any() else "")
        out.append(Problem("gaze_outside_video",
                           f"{before.sum()} gaze sample(s) before the first frame{early} and "
                           f"{after.sum()} after the last{late}"))
    return out


def _video_problems(rec: Recording) -> list[Problem]:
    out = []
    meta = rec.metadata
    n_video = meta.get("video_frame_count")
    if n_video is not None and n_video != rec.frame_count:
        out.append(Problem("frame_count_mismatch",
                           f"the video has {n_video} frames but {rec.frame_count} timestamps"))
    pts_duration = meta.get("video_duration")
    if pts_duration is not None:
        drift = abs(pts_duration - rec.duration)
        if drift > max(rec.frame_interval, 0.01):
            out.append(Problem("timestamp_drift",
                               f"video presentation times span {pts_duration:.3f} s but the "
                               f"timestamps span {rec.duration:.3f} s ({drift:.3f} s apart)"))
    if meta.get("camera_scaled_from"):
        out.append(Problem("camera_scaled",
                           f"camera intrinsics scaled from {meta['camera_scaled_from']} to "
                           f"{rec.camera.width}x{rec.camera.height}"))
    if rec.camera.model == "none":
        out.append(Problem("no_camera_model",
                           "no camera model (no intrinsics found): raw pixels treated as undistorted"))
    return out


def clock_shift(rec: Recording) -> float | None:
    """Seconds to add to the gaze's times to line up its first sample with the first
    frame, where the gaze clock does not meet the video's (under :data:`CLOCK_MEET` of
    the samples within the video, and an overlap under that share of it); None where
    it does."""
    gap = _clock_gap(rec)
    return None if gap is None else gap[1]


def _clock_gap(rec: Recording) -> tuple[float, float] | None:
    """Where the gaze clock does not meet the video's: the share of samples within the
    video and :func:`clock_shift`; None where it meets."""
    t = rec.gaze.timestamps
    if len(t) == 0:
        return None
    ft, step = rec.frame_times, rec.frame_interval
    within = float(np.mean((t >= ft[0] - step) & (t <= ft[-1] + step)))
    overlap = max(0.0, min(t[-1], ft[-1] + step) - max(t[0], ft[0]))
    if within >= CLOCK_MEET or overlap >= CLOCK_MEET * rec.duration:
        return None
    return within, float(ft[0] - t[0])


def _clock_problems(rec: Recording) -> list[Problem]:
    """A gaze clock that does not meet the video's, with the offset that would line up
    their starts."""
    gap = _clock_gap(rec)
    if gap is None:
        return []
    within, shift = gap
    t, ft = rec.gaze.timestamps, rec.frame_times
    if rec.metadata.get("format") == "generic":
        offset = float(rec.metadata.get("clock_offset_s", 0.0)) + shift
        fix = f"--offset {offset:.3f} would line up their starts"
    else:
        fix = f"shifting the gaze by {shift:+.3f} s would line up their starts"
    return [Problem("clock", f"{within:.0%} of gaze samples fall within the video: the gaze spans "
                             f"{t[0] - ft[0]:.3f}..{t[-1] - ft[0]:.3f} s and the video 0.000.."
                             f"{rec.duration:.3f} s from its first frame; the gaze seems to be on "
                             f"another clock ({fix})")]


def _plausibility_problems(rec: Recording) -> list[Problem]:
    out = []
    rate = rec.gaze_rate
    if len(rec.gaze) > 2 and not GAZE_RATE_HZ[0] <= rate <= GAZE_RATE_HZ[1]:
        out.append(Problem("gaze_rate", f"a gaze rate of {rate:.4g} Hz is implausible for an eye "
                                        "tracker: are the times in another unit (--time-unit)?"))
    xy = rec.gaze.xy[np.isfinite(rec.gaze.xy).all(axis=1)]
    if len(xy) >= 10 and (np.ptp(xy, axis=0) < GAZE_SPREAD_PX).all():
        out.append(Problem("gaze_spread", f"all gaze lies within {GAZE_SPREAD_PX:g} px (x "
                                          f"{xy[:, 0].min():.3g}..{xy[:, 0].max():.3g}, y "
                                          f"{xy[:, 1].min():.3g}..{xy[:, 1].max():.3g}): normalized "
                                          "coordinates read as pixels (--coords normalized)?"))
    return out


def check_clock(rec: Recording) -> None:
    """Raise :class:`~gazemap.errors.ConsistencyError`, naming the gaze file, where the
    gaze clock does not meet the video's (see :data:`CLOCK_MEET`)."""
    from .errors import ConsistencyError

    for problem in _clock_problems(rec):
        raise ConsistencyError(problem.message, rec.metadata.get("gaze_path"))


def describe(rec: Recording) -> tuple[dict[str, Any], list[Problem]]:
    """Summary figures and every problem found in a recording."""
    g = rec.gaze
    low = float(np.mean(g.confidence < LOW_CONFIDENCE)) if len(g) else 0.0
    summary = {
        "video": str(rec.video_path),
        "size": f"{rec.camera.width}x{rec.camera.height}",
        "duration_s": rec.duration,
        "frames": rec.frame_count,
        "frame_rate_hz": rec.frame_rate,
        "gaze_samples": len(g),
        "gaze_rate_hz": rec.gaze_rate,
        "low_confidence_share": low,
        "camera_model": rec.camera.model,
        "device": rec.metadata.get("device", "unknown"),
        "format": rec.metadata.get("format", "unknown"),
        "clock": rec.metadata.get("clock", "one clock for gaze and video"),
        "clock_offset_s": float(rec.metadata.get("clock_offset_s", 0.0)),
        "gaze_start_s": float(g.timestamps[0] - rec.frame_times[0]) if len(g) else float("nan"),
        "gaze_file": str(rec.metadata.get("gaze_path", "")) + (
            f" ({rec.metadata['gaze_table']})" if rec.metadata.get("gaze_table") else ""),
    }
    problems = [Problem("reader", str(w)) for w in rec.metadata.get("warnings", [])]
    problems += _clock_problems(rec) + _plausibility_problems(rec)
    problems += _gap_problems(rec) + _coverage_problems(rec) + _video_problems(rec)
    return summary, problems


def section_frames(rec: Recording, start: float | None, end: float | None,
                   by_frames: bool = False) -> tuple[int, int] | None:
    """The frames (first, stop) from ``start`` to ``end``: seconds from the first frame
    (``by_frames``: frame numbers, ``end`` included); None where neither is given."""
    from .errors import ConfigError

    if start is None and end is None:
        return None
    if by_frames:
        first = int(start) if start is not None else 0
        stop = int(end) + 1 if end is not None else rec.frame_count
    else:
        rel = rec.frame_times - rec.frame_times[0]
        first = int(np.searchsorted(rel, start, side="left")) if start is not None else 0
        stop = int(np.searchsorted(rel, end, side="right")) if end is not None else rec.frame_count
    if not 0 <= first < stop <= rec.frame_count:
        raise ConfigError(f"section {start}..{end} holds no frames of the video "
                          f"(0..{rec.frame_count - 1})")
    return first, stop
