"""The default method's per-frame loop (gazemap.tracking.anchor): a reference's step into
a frame, following on from a hand-over, and the frames a chunk hands on."""

from __future__ import annotations

import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.geometry import apply
from gazemap.references import Reference
from gazemap.tracking import align, anchor, snap
from gazemap.tracking.anchor import AnchorTracker, step_frame
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.homography import Estimate
from gazemap.tracking.points import seed_points
from gazemap.tracking.prepared import prepare_reference
from gazemap.tracking.search import FrameFeatures
from gazemap.tracking.state import LOST, REGISTERED, TRACKED, FrameGaze, RefState

from .scenes import (
    FOLLOWED_FRAME_FROM_REF,
    NUDGE,
    blob_context,
    followed_chunk,
    half_hidden,
    noise_texture,
    off_ref_px,
    render,
    texture_context,
)

NOT_FOUND = Estimate(None, 0, 0, "too few matches")


def _step(ctx, chunk, prepared, state, gray):
    return step_frame(ctx, chunk, prepared, state, gray, gray, FrameFeatures(ctx, gray, None))


def _weak_state_step(gray: np.ndarray, monkeypatch) -> tuple[tuple[int, int], RefState]:
    """One step of a reference followed at ``FOLLOWED_FRAME_FROM_REF`` (1.5, 1 px off, no
    tracked points left) into ``gray``, where keypoint registration fails."""
    ctx, prepared = texture_context()
    monkeypatch.setattr(anchor, "register_in_region", lambda *a: NOT_FOUND)
    state = RefState(ref_from_undistorted=np.linalg.inv(FOLLOWED_FRAME_FROM_REF) @ NUDGE, since_anchor=3)
    return _step(ctx, followed_chunk(ctx, gray), prepared, state, gray), state


def test_followed_reference_is_aligned_to_itself_where_keypoints_fail(monkeypatch):
    frame_from_ref = FOLLOWED_FRAME_FROM_REF
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    (status, count), state = _weak_state_step(gray, monkeypatch)
    # without the alignment in place the reference is dropped and found again by a
    # whole-frame search (REGISTERED)
    assert status == TRACKED and count >= TrackerConfig().min_inliers
    assert off_ref_px(state.ref_from_undistorted, frame_from_ref, np.array([[256.0, 256.0]])) < 0.15
    assert state.since_anchor == 0 and state.origin_gray is gray  # followed from here on
    assert len(state.origin) == len(state.raw) == count


def test_reference_gone_from_view_is_not_aligned_in_place(monkeypatch):
    (status, count), state = _weak_state_step(np.full((720, 1280), 90, np.uint8), monkeypatch)
    assert (status, count) == (LOST, 0) and state.ref_from_undistorted is None


def test_follow_on_follows_a_moving_reference_until_it_is_gone(monkeypatch):
    """A texture moving 3 px per frame across 14 frames (past one anchor interval), then a
    frame without it: followed in every textured frame after the first, at its true
    pose, aligned to the reference at the anchor interval and where tracking fails, and
    no frame read past the one without it."""
    ref = noise_texture(512)
    ctx, prepared = texture_context()
    tracker = AnchorTracker(ctx.camera, ctx.p, [prepared])
    poses = [FOLLOWED_FRAME_FROM_REF + np.array([[0, 0, 3.0 * i], [0, 0, -1.0 * i], [0, 0, 0]])
             for i in range(14)]
    frames = [(i, render(ref, pose, (1280, 720))) for i, pose in enumerate(poses)]
    blank = np.full((720, 1280), 90, np.uint8)
    frames += [(14, blank), (15, frames[13][1])]
    read: list[int] = []

    def reading():
        for index, frame in frames:
            read.append(index)
            yield index, frame

    aligned_at: list[int] = []
    snapped_at: list[int] = []
    anchored_at: list[int] = []

    def spied(name, seen):
        real = getattr(anchor, name)

        def spy(ctx, prepared_ref, state, gray, **kw):
            seen.append(next(i for i, f in frames if f is gray))
            return real(ctx, prepared_ref, state, gray, **kw)
        monkeypatch.setattr(anchor, name, spy)

    spied("align_in_place", aligned_at)
    spied("snap_tracked", snapped_at)
    spied("snap_anchor", anchored_at)
    followed = list(tracker.follow_on(prepared, np.linalg.inv(poses[0]), reading()))
    assert [f[0] for f in followed] == list(range(1, 14))
    interval = TrackerConfig().anchor_interval
    assert anchored_at == [interval] and aligned_at == [14]  # the anchor by the snap, then lost
    assert snapped_at == [i for i in range(1, 14) if i != interval]  # every tracked frame, as in a chunk
    assert read == list(range(15))
    q = np.array([[256.0, 256.0], [100.0, 400.0]])
    for (_, gray, h, count, _), pose, (_, frame) in zip(followed, poses[1:], frames[1:14], strict=True):
        assert gray is frame
        assert count >= TrackerConfig().min_tracked
        assert off_ref_px(h, pose, q) < 0.05  # ref px


@pytest.mark.parametrize("anchor_snap, snap_holds, misses, by", [
    (True, True, 0, "snap"), (True, False, 0, "corners"), (False, True, 0, "corners"),
    (True, True, 3, "corners alone")])
def test_anchor_frame_is_aligned_without_keypoints_while_tracking_holds(monkeypatch, anchor_snap, snap_holds,
                                                                       misses, by):
    """At an anchor frame a reference followed by its tracked points is aligned to itself
    from the tracked homography (1.5, 1 px off here), without keypoints: as a tracked
    frame is snapped, its points seeded afresh from that (``anchor_snap``); by its
    corners and then densely where the snap fails (the state as it was before) or
    ``anchor_snap`` is off; by its corners alone, no dense alignment tried, while its
    tracked frames' dense snap has failed ``dense_patience`` (3) times in a row."""
    config = TrackerConfig(anchor_snap=anchor_snap, dense_patience=3)
    ctx, prepared = texture_context(config)
    gray = render(noise_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    monkeypatch.setattr(anchor, "register_in_region", lambda *a: pytest.fail("registered by keypoints"))
    polished: list[int] = []
    polish = align.polish_dense
    monkeypatch.setattr(align, "polish_dense", lambda *a: polished.append(1) or polish(*a))
    dense = snap.snap_dense
    tried: list[int] = []
    monkeypatch.setattr(snap, "snap_dense", lambda *a: tried.append(1) or (dense(*a) and snap_holds))
    start = np.linalg.inv(FOLLOWED_FRAME_FROM_REF) @ NUDGE
    state = RefState(ref_from_undistorted=start.copy(), since_anchor=config.anchor_interval - 1,
                     dense_misses=misses)
    seed_points(ctx, prepared, state, gray)
    state.origin, state.origin_gray = state.raw.copy(), gray
    seeded = state.raw.copy()
    status, count = _step(ctx, followed_chunk(ctx, gray), prepared, state, gray)
    assert status == REGISTERED and count >= config.min_tracked
    assert polished == ([1] if by == "corners" else [])  # the corners' alignment is polished densely
    assert tried == ([] if by == "corners alone" or not anchor_snap else [1])
    q = np.array([[256.0, 256.0], [100.0, 400.0]])
    assert off_ref_px(state.ref_from_undistorted, FOLLOWED_FRAME_FROM_REF, q) < 0.05
    assert off_ref_px(start, FOLLOWED_FRAME_FROM_REF, q) > 2.0  # it was moved there
    assert state.since_anchor == 0 and state.origin_gray is gray and state.origin is not None
    assert len(state.raw) != len(seeded) or not np.array_equal(state.raw, seeded)  # seeded afresh


@pytest.mark.parametrize("points, min_kept, status", [(16, 12, TRACKED), (16, 24, LOST), (8, 12, LOST)])
def test_half_hidden_reference_is_kept_on_its_tracked_points(monkeypatch, points, min_kept, status):
    """Too few tracked points are left to count as strong (``min_tracked`` 24: a person
    hides most of the picture), and the re-registration and the alignment both fail.
    With at least ``min_kept`` of them the reference stays located, at its true pose.
    (Following it by its blocks in view, which would find it in this frame, is off here.)"""
    ctx, prepared = texture_context(TrackerConfig(min_kept=min_kept, coast=False))
    frame_from_ref = FOLLOWED_FRAME_FROM_REF
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    monkeypatch.setattr(anchor, "register_in_region", lambda *a: NOT_FOUND)
    monkeypatch.setattr(anchor, "align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(anchor, "search_reference", lambda *a: NOT_FOUND)
    g = np.linspace(60, 450, 4)
    ref_pts = np.array([[x, y] for x in g for y in g])[:points]
    raw = apply(frame_from_ref, ref_pts).astype(np.float32).reshape(-1, 1, 2)
    state = RefState(ref_from_undistorted=np.linalg.inv(frame_from_ref), raw=raw, ref=ref_pts,
                     velocity=np.zeros_like(raw), since_anchor=3)
    found, count = _step(ctx, followed_chunk(ctx, gray), prepared, state, gray)
    assert found == status
    if status == TRACKED:
        assert count == points
        assert off_ref_px(state.ref_from_undistorted, frame_from_ref, np.array([[256.0, 256.0]])) < 0.05
    else:
        assert state.ref_from_undistorted is None


@pytest.mark.parametrize("step, coast, outcome", [(-27.0, True, "realigned"), (-6.0, False, "carried"),
                                                 (-6.0, True, "blocks")])
def test_a_picture_tracked_into_a_fast_turn_is_aligned_in_the_smeared_frame(monkeypatch, step, coast,
                                                                             outcome):
    """In a fast turn the tracked points run low (14, under ``min_tracked``) and their
    homography drifts (here 3 px off in the frame); keypoints fail on the smear.  Where the
    view moves by ``whole_min_motion_px`` or more per frame, the reference is aligned in the
    smeared frame from the tracked homography: back at its true pose, with fresh points.
    In a slower view its blocks put it back (:func:`~gazemap.tracking.coast.coast`);
    without them the tracked points carry on as they are."""
    ctx, chunk, prepared, gray, frame_from_ref, _ = blob_context(True, step, TrackerConfig(coast=coast))
    monkeypatch.setattr(anchor, "register_in_region", lambda *a: NOT_FOUND)
    monkeypatch.setattr(anchor, "align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(anchor, "track", lambda *a: 14)
    off = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]]) @ frame_from_ref
    ref_pts = np.array([[x, y] for x in np.linspace(60, 320, 7) for y in (80.0, 220.0)])
    raw = apply(off, ref_pts).astype(np.float32).reshape(-1, 1, 2)
    state = RefState(ref_from_undistorted=np.linalg.inv(off), raw=raw, ref=ref_pts,
                     velocity=np.zeros_like(raw), since_anchor=3)
    status, count = _step(ctx, chunk, prepared, state, gray)
    assert status == TRACKED
    corners = np.array([[0.0, 0.0], [384.0, 0.0], [384.0, 300.0], [0.0, 300.0]])
    err = off_ref_px(state.ref_from_undistorted, frame_from_ref, corners)
    if outcome == "realigned":
        assert count >= ctx.cfg.min_tracked and err < 0.005 * 384
    elif outcome == "blocks":
        assert count == len(state.raw) >= ctx.cfg.coast_min_blocks and err < 0.005 * 384
    else:
        assert count == 14 and err > 0.015 * 384


@pytest.mark.parametrize("hidden, coast, status", [(0.6, True, TRACKED), (0.6, False, LOST),
                                                   (1.0, True, LOST)])
def test_a_half_hidden_picture_is_followed_through_a_turn_by_its_blocks_in_view(
        monkeypatch, hidden, coast, status):
    """The view turns 22 px in a frame and someone hides 60 % of the picture: no tracked
    point is left and every alignment of the whole picture fails.  The blocks left in view,
    looked for where the view's motion puts them, keep it located at its true pose; with
    ``coast`` off it is lost, and wholly hidden it is lost too."""
    ctx, prepared = texture_context(TrackerConfig(coast=coast))
    before = FOLLOWED_FRAME_FROM_REF
    now = np.array([[1.0, 0.0, -22.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ before
    gray = half_hidden(now, hidden, smear=11.0)
    chunk = followed_chunk(ctx, gray)
    chunk.gate.step = np.array([-22.0, 0.0])
    for failing in ("register_in_region", "search_reference"):
        monkeypatch.setattr(anchor, failing, lambda *a: NOT_FOUND)
    monkeypatch.setattr(anchor, "align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(anchor, "aligned_smeared", lambda *a: False)
    state = RefState(ref_from_undistorted=np.linalg.inv(before), since_anchor=3)
    found, count = _step(ctx, chunk, prepared, state, gray)
    assert found == status
    if status == TRACKED:
        assert count == len(state.raw) >= TrackerConfig().coast_min_blocks
        q = np.array([[400.0, 100.0], [400.0, 400.0], [256.0, 256.0]])  # in view, and hidden
        assert off_ref_px(state.ref_from_undistorted, now, q) < 0.5  # ref px
        assert state.origin_gray is gray  # its points are followed from this frame on


def test_each_frame_is_handed_on_with_the_views_motion_into_it(monkeypatch):
    """The frame hook gets the view's motion into each frame (for the occlusion check's
    look through motion blur): a textured view whose content moves 12 px right and 4 px up
    a frame, measured to within 1 px; the first frame of a chunk, with nothing before it,
    none.  Frames filled in backwards (a reference found in frame 3 and followed back to
    frame 0) are handed on again with their own motion, not the newest frame's."""
    texture = noise_texture(900)
    camera = CameraModel.ideal(640, 480)
    frames = [(i, np.ascontiguousarray(texture[100 + 4 * i: 580 + 4 * i, 200 - 12 * i: 840 - 12 * i]))
              for i in range(6)]
    prepared = prepare_reference(Reference("tex", texture[:256, :256].copy()), TrackerConfig())
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(), [prepared])
    at = iter(range(6))

    def step(ctx, chunk, ref, s, gray, prev, search):
        if next(at) < 3:
            return LOST, 0
        s.ref_from_undistorted = np.eye(3)
        return REGISTERED, 50

    monkeypatch.setattr(anchor, "step_frame", step)
    monkeypatch.setattr(anchor, "backfill", lambda *a: [2, 1, 0])
    seen: list[tuple[int, np.ndarray]] = []
    tracker.run_chunk(frames, 0, 6, on_frame=lambda index, gray, hs, motion: seen.append((index, motion)))
    assert [i for i, _ in seen] == [0, 1, 2, 2, 1, 0, 3, 4, 5]
    for index, motion in seen:
        assert motion == pytest.approx([0.0, 0.0] if index == 0 else [12.0, -4.0], abs=1.0)


def test_tracked_frames_are_snapped_where_the_gaze_is_near_the_picture(monkeypatch):
    """A texture moving 3 px per frame, looked at in frames 0-2, just left of it in frames
    3-5 (60 of its 512 px off, within the margin) and not after (the gaze at the far
    corner of the view): only frames whose gaze point is on or near the picture are
    snapped to the reference (``snap_gaze_margin``), the others stay located by their
    tracked points at the true pose; without the gaze every tracked frame is snapped."""
    ref = noise_texture(512)
    ctx, prepared = texture_context()
    poses = [FOLLOWED_FRAME_FROM_REF + np.array([[0, 0, 3.0 * i], [0, 0, -1.0 * i], [0, 0, 0]])
             for i in range(12)]
    frames = [(i, render(ref, pose, (1280, 720))) for i, pose in enumerate(poses)]
    looked_at = [[256.0, 256.0]] * 3 + [[-60.0, 256.0]] * 3  # reference px
    near = np.array([apply(pose, np.array([xy]))[0] for pose, xy in zip(poses[:6], looked_at, strict=True)])
    raw = np.vstack([near, np.tile([1260.0, 700.0], (6, 1))])
    gaze = FrameGaze(raw, ctx.camera.undistorted_from_raw(raw, ctx.p))
    snapped: list[int] = []
    snap = anchor.snap_tracked

    def snap_spy(ctx, prepared_ref, state, gray):
        snapped.append(next(i for i, f in frames if f is gray))
        return snap(ctx, prepared_ref, state, gray)

    monkeypatch.setattr(anchor, "snap_tracked", snap_spy)
    tracker = AnchorTracker(ctx.camera, ctx.p, [prepared])
    for given, expected in ((gaze, set(range(1, 6))), (None, set(range(1, 12)))):
        snapped.clear()
        res = tracker.run_chunk(iter(frames), 0, 12, gaze=given)
        tracked = {i for i in range(12) if res.status["tex"][i] == TRACKED}
        assert set(snapped) == expected & tracked and tracked >= {1, 2, 3, 6, 7, 8}
        q = np.array([[256.0, 256.0], [100.0, 400.0]])
        for h, pose in zip(res.homographies["tex"], poses, strict=True):
            assert off_ref_px(h, pose, q) < 0.1  # ref px
