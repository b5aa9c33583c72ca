"""The default method: every frame registered to each reference itself, so errors
cannot accumulate along a chain.

Per reference and frame:

1. **Track.** Corners anchored on the reference (their reference coordinates fixed
   when they were seeded) are followed with pyramidal Lucas–Kanade flow from the frame
   they were seeded in (forward–backward checked; one flow step from the registration,
   so errors do not add up from frame to frame); their undistorted positions against
   their fixed reference coordinates give ``ref_from_frame`` by MAGSAC.  That homography
   is then re-estimated from the points aligned to the reference itself, warped into the
   frame (``snap``).
2. **Anchor.** Every ``anchor_interval`` frames the reference itself is aligned to the
   frame from the tracked homography (its corners by Lucas-Kanade, then densely by ECC)
   and new corners are seeded from that.  Where that fails, and whenever tracking
   weakens, the frame is registered afresh against the reference's own features
   (RootSIFT, FLANN, ratio test, MAGSAC) in the region where the reference is expected,
   then aligned the same way.  Where both fail (someone in front of part of the picture,
   often in a turn that smears it), the blocks of it left in view carry it where enough
   of them agree on one move (:mod:`~gazemap.tracking.blocks`), and failing that it stays
   located on its tracked points while at least ``min_kept`` hold.
3. **Search.** A reference that is not located is searched for in the whole frame with
   ORB, around the gaze point with SIFT and, when it was lost while followed, with SIFT
   where it was, so one that leaves view or is hidden and comes back is found again.  A
   search is repeated only when the view has moved since the last one (sparse flow at
   quarter resolution measures it) or after ``search_max_interval`` frames: a still view
   that showed nothing shows nothing new.

Every homography is validated: inlier count and share, a convex, unmirrored, not too
small or oblique outline, the reference in front of the camera.  Keypoints are
detected on the raw frame and their coordinates undistorted (no frame is remapped).

The per-frame loop is here (:meth:`AnchorTracker.run_chunk`, :func:`step_frame`); what it
calls lives beside it: :mod:`.points` (tracked points), :mod:`.snap` (a tracked frame
aligned to the reference), :mod:`.align` (the corner and dense alignments), :mod:`.search`
(keypoints), :mod:`.coast` (blocks), :mod:`.backward` (the backward passes),
:mod:`.view` (where a reference lies in a frame) and :mod:`.motion` (the view's motion).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import within_grown
from ..camera import CameraModel
from ..geometry import apply
from ..lattice import RawLattice
from .align import align_in_place, aligned_smeared
from .backward import backfill, settle_back
from .coast import coast
from .config import TrackerConfig
from .motion import MotionGate, moving_fast
from .points import seed_confirmed, track
from .prepared import PreparedReference, prepare_reference
from .search import FrameFeatures, register_in_region, search_due, search_reference
from .snap import snap_anchor, snap_tracked
from .state import (
    LOST,
    REGISTERED,
    TRACKED,
    Array,
    ChunkResult,
    ChunkState,
    Context,
    Followed,
    FrameGaze,
    FrameHook,
    RefState,
    Status,
)

__all__ = ["LOST", "REGISTERED", "TRACKED", "Status", "ChunkResult", "AnchorTracker", "PreparedReference",
           "prepare_reference", "step_frame"]


class AnchorTracker:
    """Registers frames to references; one instance per recording."""

    def __init__(self, camera: CameraModel, p: Array, references: list[PreparedReference],
                 config: TrackerConfig = TrackerConfig(), lattice: RawLattice | None = None):
        self.refs = references
        self.ctx = Context(camera, p, config, lattice if lattice is not None else RawLattice(camera, p))

    def run_chunk(self, frames: Iterable[tuple[int, NDArray[np.uint8]]], start: int, count: int,
                  on_frame: FrameHook | None = None, gaze: FrameGaze | None = None,
                  core: int | None = None) -> ChunkResult:
        """Process ``count`` consecutive frames starting with a fresh search, with each
        frame's gaze point (``gaze``, row k the chunk's k-th frame) as the search's hint.

        With ``core``, frames from ``core`` on are a look-ahead: processing stops there
        unless a reference is lost at frame ``core - 1``, and once every such reference
        has been found again (and followed back).  OpenCV's random state is seeded with
        the frame's number before each reference's step, so that a reference's results
        depend neither on how the chunk is reached (cache, cluster worker, another run)
        nor on the other references."""
        ctx = self.ctx
        names = [r.reference.name for r in self.refs]
        hs = {n: np.full((count, 3, 3), np.nan) for n in names}
        st = {n: np.zeros(count, np.int8) for n in names}
        inl = {n: np.zeros(count, np.int32) for n in names}
        states = {n: RefState() for n in names}
        chunk = ChunkState.new(ctx, gaze_given=gaze is not None)
        history: deque[NDArray[np.uint8]] = deque(maxlen=ctx.cfg.backfill_frames + 1)
        prev = None
        for index, frame in frames:
            k = index - start
            if core is not None and k >= core:
                missing = [n for n in names if st[n][core - 1] == LOST and not st[n][core - 1:k].any()]
                if not missing:
                    break
            gray = np.ascontiguousarray(frame)
            history.append(gray)
            chunk.gate.update(gray)
            chunk.view_motion.append(chunk.gate.step.copy())
            point = gaze.at(k) if gaze is not None else None
            chunk.gaze_history.append(None if point is None else point[1])
            search = FrameFeatures(ctx, gray, None if point is None else point[0])
            for ref in self.refs:
                n = ref.reference.name
                cv2.setRNGSeed(index)
                status, count_in = step_frame(ctx, chunk, ref, states[n], gray, prev, search)
                st[n][k], inl[n][k] = status, count_in
                h = states[n].ref_from_undistorted
                if h is not None and status != LOST:
                    hs[n][k] = h
                filled: list[int] = []
                if status == REGISTERED and k > 0 and st[n][k - 1] == LOST:
                    filled = backfill(ctx, chunk, ref, states[n], k, history, hs[n], st[n], inl[n])
                elif status == REGISTERED and k > 0 and st[n][k - 1] == TRACKED and ctx.cfg.settle_back:
                    filled = settle_back(ctx, chunk, ref, states[n], k, history, hs[n], st[n])
                if on_frame is not None:
                    for j in filled:  # let the caller see the frames now located or moved
                        on_frame(start + j, history[j - k - 1], {n: hs[n][j]}, chunk.view_motion[j - k - 1])
            prev = gray
            if on_frame is not None:
                on_frame(index, gray, {n: (hs[n][k] if st[n][k] else None) for n in names},
                         chunk.view_motion[-1])
        return ChunkResult(start, hs, st, inl)

    def follow_on(self, ref: PreparedReference, h: Array, frames: Iterable[tuple[int, NDArray[np.uint8]]]
                  ) -> Iterator[Followed]:
        """Follow a reference located by ``h`` (``ref_from_undistorted``) in the first of
        ``frames`` into the next ones, as a chunk follows it (tracked points, snapped to
        the reference; aligned to it every ``anchor_interval`` frames and where tracking
        weakens); yields a :class:`~gazemap.tracking.state.Followed` per following frame and
        stops at the first where neither holds (reading no further frames).  Hands a
        reference over from one chunk to the next, whose fresh search can miss a far or
        pale picture that was being followed."""
        ctx = self.ctx
        s, prev, cfg = RefState(ref_from_undistorted=h.copy()), None, ctx.cfg
        gate = MotionGate(ctx.camera.width, ctx.camera.height)
        for index, frame in frames:
            gray = np.ascontiguousarray(frame)
            gate.update(gray)
            if prev is None:
                seed_confirmed(ctx, ref, s, gray)
                s.origin, s.origin_gray = s.raw.copy(), gray
                prev = gray
                continue
            cv2.setRNGSeed(index)
            count = track(ctx, s, prev, gray, ref) if len(s.raw) else 0
            s.since_anchor += 1
            weak = count < cfg.min_tracked
            anchored = not weak and s.since_anchor >= cfg.anchor_interval and _anchored(ctx, ref, s, gray)
            if anchored or (weak and align_in_place(ctx, ref, s, gray)):
                count = len(s.raw)
            elif weak:
                break
            elif cfg.snap:
                snap_tracked(ctx, ref, s, gray)
            assert s.ref_from_undistorted is not None
            yield Followed(index, gray, s.ref_from_undistorted.copy(), count, gate.step.copy())
            prev = gray


def step_frame(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
               prev: NDArray[np.uint8] | None, search: FrameFeatures) -> tuple[Status, int]:
    """One reference's step into frame ``gray`` (``prev`` before it): track, align or
    register, and search where it is not located; its status there and the points or
    inliers that hold it."""
    cfg = ctx.cfg
    tracked = 0
    s.predicted = None
    if s.ref_from_undistorted is not None and prev is not None and len(s.raw):
        tracked = track(ctx, s, prev, gray, ref)
        if tracked >= cfg.min_kept:
            s.predicted = s.ref_from_undistorted.copy()
    s.since_anchor += 1
    s.since_search += 1
    s.since_window += 1
    weak = s.ref_from_undistorted is None or tracked < cfg.min_tracked
    if s.ref_from_undistorted is not None and (weak or s.since_anchor >= cfg.anchor_interval):
        held = anchor_step(ctx, chunk, ref, s, gray, tracked, weak)
        if held is not None:
            return held
    if s.ref_from_undistorted is None and search_due(ctx, chunk, s):
        s.since_search, s.motion_at_search = 0, chunk.gate.total
        s.sharpness_at_search, s.view_at_search = chunk.gate.sharpness, chunk.gate.small
        est = search_reference(ctx, chunk, ref, s, gray, search)
        if est:
            register_in_region(ctx, ref, s, gray)  # refine at full resolution where possible
            return REGISTERED, est.inliers
    if s.ref_from_undistorted is None:
        return LOST, 0
    if tracked and _snaps(ctx, chunk, ref, s):
        snap_tracked(ctx, ref, s, gray)
    return TRACKED, tracked


def _snaps(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState) -> bool:
    """Whether a tracked frame is snapped to the reference (``snap``): where the chunk is
    given the gaze, only where the frame's gaze point lies on the picture or within
    ``snap_gaze_margin`` of its size around it.  The snap, the densest alignment of a
    tracked frame, is what holds a gaze sample's place on the picture and the occlusion
    check's look at it; a picture the gaze is away from stays located by its tracked
    points."""
    cfg = ctx.cfg
    if not cfg.snap or cfg.snap_gaze_margin is None or not chunk.gaze_given:
        return cfg.snap
    und = chunk.gaze_history[-1] if chunk.gaze_history else None
    if und is None:
        return False
    assert s.ref_from_undistorted is not None
    on_ref = apply(s.ref_from_undistorted, np.reshape(und, (1, 2)))
    return bool(within_grown(on_ref, ref.reference.size, cfg.snap_gaze_margin)[0])


def _anchored(ctx: Context, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8]) -> bool:
    """An anchor frame of a reference that tracking holds aligned to the reference: as a
    tracked frame is snapped (``anchor_snap``), else by its corners (and their polish);
    by its corners alone while its tracked frames' dense snap keeps failing
    (``dense_patience``): the dense alignments would fail here too."""
    cfg = ctx.cfg
    dense = s.dense_misses < cfg.dense_patience
    if dense and cfg.anchor_snap and cfg.snap_dense and snap_anchor(ctx, ref, s, gray):
        return True
    return align_in_place(ctx, ref, s, gray, polish=dense and bool(cfg.polish))


def anchor_step(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState,
                gray: NDArray[np.uint8], tracked: int, weak: bool) -> tuple[Status, int] | None:
    """A followed reference's anchor frame (every ``anchor_interval`` frames, or where its
    ``tracked`` points are too few: ``weak``): aligned in place, else registered in its
    region, else kept by what still holds (the tracked homography, the smeared frame's
    alignment, the blocks in view, the points left).  Its status and count, or None where
    nothing holds: it is then lost, and searched for at once."""
    cfg = ctx.cfg
    if not weak and _anchored(ctx, ref, s, gray):
        return REGISTERED, len(s.raw)
    est = register_in_region(ctx, ref, s, gray)
    if est:
        return REGISTERED, est.inliers
    if not weak:  # the alignment from it just failed: the tracked homography stands
        return TRACKED, tracked
    h = s.ref_from_undistorted
    assert h is not None
    if moving_fast(ctx, chunk) and aligned_smeared(ctx, chunk, ref, s, gray, h):
        return TRACKED, len(s.raw)
    if align_in_place(ctx, ref, s, gray):
        return TRACKED, len(s.raw)
    h = s.ref_from_undistorted  # a failed alignment leaves the homography it started from
    assert h is not None
    if cfg.coast and coast(ctx, ref, s, gray, h if tracked >= cfg.min_kept else None, h, chunk.gate.step):
        return TRACKED, len(s.raw)
    if tracked >= cfg.min_kept:  # partly hidden (a person in front): keep following
        return TRACKED, tracked
    s.where_lost, s.motion_at_loss = s.ref_from_undistorted, chunk.gate.total
    s.ref_from_undistorted = None
    s.since_search = cfg.search_max_interval  # search again at once
    return None
