"""What the default method keeps while it registers frames: the statuses it gives a
frame, what every step reads (:class:`Context`), a reference's state within a chunk
(:class:`RefState`), the chunk's own (:class:`ChunkState`), and what a chunk returns
(:class:`ChunkResult`)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..camera import CameraModel
from ..lattice import RawLattice
from .config import TrackerConfig
from .motion import MotionGate

__all__ = ["Array", "Status", "LOST", "REGISTERED", "TRACKED", "Context", "RefState", "Saved",
           "ChunkState", "ChunkResult", "FrameHook", "FrameGaze", "Followed"]

Array = NDArray[np.floating]  # float32 or float64


class Status(IntEnum):
    """A reference's status in a frame, as stored in int8 arrays."""

    LOST = 0
    """Not located (out of view, hidden, or not found)."""
    REGISTERED = 1
    """Aligned to the reference itself in this frame (keypoints or its own pixels)."""
    TRACKED = 2
    """Followed from earlier (or later) frames by its tracked points or blocks."""


LOST, REGISTERED, TRACKED = Status.LOST, Status.REGISTERED, Status.TRACKED


@dataclass(frozen=True)
class Context:
    """What every step of the method reads: the scene camera, the pinhole view frames are
    undistorted into (``p``, its camera matrix), the settings, and the undistorted raw
    pixels the dense maps of crops are made from (a job's trackers share one)."""

    camera: CameraModel
    p: Array
    cfg: TrackerConfig
    lattice: RawLattice

    def __post_init__(self) -> None:
        # settings left to the mode are those against a reference image unless settled
        # before (the keyframe mode settles them for a keyframe)
        object.__setattr__(self, "cfg", self.cfg.settled(keyframe=False))

    @property
    def px(self) -> float:
        """Pixels of this view per pixel of a 1280 px wide one: thresholds are given at 1280."""
        return self.camera.width / 1280.0


class Saved(NamedTuple):
    """A reference's homography and tracked points, to put back with :meth:`RefState.restore`."""

    ref_from_undistorted: Array | None
    raw: NDArray[np.float32]
    ref: Array
    velocity: NDArray[np.float32]


@dataclass
class RefState:
    """One reference's state within a chunk."""

    ref_from_undistorted: Array | None = None
    """Where it is: reference px from undistorted frame px; None where not located."""
    raw: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 1, 2), np.float32))
    """Its tracked points in the raw frame (N, 1, 2)."""
    ref: Array = field(default_factory=lambda: np.zeros((0, 2)))
    """Their reference coordinates (N, 2), fixed when they were seeded."""
    velocity: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 1, 2), np.float32))
    """Their last motion (raw px a frame)."""
    origin: NDArray[np.float32] | None = None
    """The points in the frame they were seeded in."""
    origin_gray: NDArray[np.uint8] | None = None
    """That frame."""
    since_anchor: int = 0
    since_search: int = 10**9
    motion_at_search: float = -1e18
    sharpness_at_search: float = 0.0
    since_window: int = 10**9
    motion_at_window: float = -1e18
    view_at_search: NDArray[np.uint8] | None = None
    view_at_window: NDArray[np.uint8] | None = None
    coasted: int = 0
    """Frames followed by blocks (:func:`~gazemap.tracking.coast.coast`) since the last alignment."""
    where_lost: Array | None = None
    """``ref_from_undistorted`` where it was last followed, when that was lost."""
    motion_at_loss: float = 0.0
    """:attr:`MotionGate.total` then."""
    dense_misses: int = 0
    """Tracked frames in a row whose dense snap failed."""
    dense_rest: int = 0
    """Tracked frames still to be snapped by their points alone (``dense_patience``)."""
    predicted: Array | None = None
    """This frame's ``ref_from_undistorted`` from its tracked points, before any registration."""

    def saved(self) -> Saved:
        """The homography and tracked points, to put back with :meth:`restore`."""
        return Saved(self.ref_from_undistorted, self.raw, self.ref, self.velocity)

    def restore(self, saved: Saved) -> None:
        """Put back the homography and tracked points kept by :meth:`saved`."""
        self.ref_from_undistorted, self.raw, self.ref, self.velocity = saved


@dataclass
class ChunkState:
    """What a chunk keeps of its last frames, for every reference: the view's motion
    (:class:`MotionGate`), the undistorted gaze and the view's motion into each of the
    last ``backfill_frames + 1`` frames (px, a vector), and the camera's turn from frame
    j + 1 into frame j, by j (every reference followed back through those frames takes
    the same); and whether the chunk is given the gaze at all (``gaze_given``: a frame
    without a gaze point then has none to map)."""

    gate: MotionGate
    gaze_history: deque[Array | None]
    view_motion: deque[Array]
    turns: dict[int, Array | None] = field(default_factory=dict)
    gaze_given: bool = False

    @classmethod
    def new(cls, ctx: Context, gaze_given: bool = False) -> ChunkState:
        """A chunk's fresh state: a new motion gate and histories as long as the backfill."""
        keep = ctx.cfg.backfill_frames + 1
        return cls(MotionGate(ctx.camera.width, ctx.camera.height), deque(maxlen=keep), deque(maxlen=keep),
                   gaze_given=gaze_given)


@dataclass
class ChunkResult:
    """Per reference: ``ref_from_undistorted`` (F, 3, 3; NaN where not located),
    status (F,) and inlier counts (F,) for frames ``start .. start + F - 1``."""

    start: int
    homographies: dict[str, Array]
    status: dict[str, NDArray[np.int8]]
    inliers: dict[str, NDArray[np.int32]]


FrameHook = Callable[[int, NDArray[np.uint8], dict[str, Array | None], Array], None]
"""Called with each frame processed or filled in: its index, the frame, each reference's
``ref_from_undistorted`` there (None where not located) and the view's motion into it
(px, a vector)."""


class Followed(NamedTuple):
    """A frame a reference was followed into (:meth:`AnchorTracker.follow_on`): its number,
    the frame, ``ref_from_undistorted`` there, the points that hold it, and the view's
    motion into it (px, a vector)."""

    number: int
    frame: NDArray[np.uint8]
    ref_from_undistorted: Array
    points: int
    motion: Array


class FrameGaze(NamedTuple):
    """Each frame's gaze point, the hint a chunk's search looks around: row k is the
    chunk's k-th frame, in raw pixels and in the undistorted view (NaN rows where a
    frame has none)."""

    raw: Array
    undistorted: Array

    def at(self, k: int) -> tuple[Array, Array] | None:
        """The raw and undistorted point of the chunk's k-th frame, or None."""
        if k >= len(self.raw) or not np.isfinite(self.raw[k]).all():
            return None
        return self.raw[k], self.undistorted[k]
