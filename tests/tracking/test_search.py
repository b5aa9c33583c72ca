"""Finding a reference by its keypoints (gazemap.tracking.search): a registration taken
and aligned, the search around the gaze, where it was lost and as a whole picture, and
the whole-frame search at a bounded size."""

from __future__ import annotations

import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.geometry import apply
from gazemap.references import Reference
from gazemap.tracking import align, anchor, search
from gazemap.tracking.anchor import AnchorTracker
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.homography import Estimate
from gazemap.tracking.prepared import prepare_reference
from gazemap.tracking.search import FrameFeatures, accept, find_whole, register, search_orb, search_reference
from gazemap.tracking.state import RefState

from .scenes import (
    FOLLOWED_FRAME_FROM_REF,
    blob_context,
    context,
    followed_chunk,
    noise_texture,
    occluded_texture,
    off_ref_px,
    off_the_blob,
    render,
    slanted,
    smooth_texture,
    texture_context,
)

GRID = np.array([[x, y] for x in range(40, 480, 55) for y in range(40, 480, 55)], np.float64)
"""Reference points of matches on a 512 px picture."""


@pytest.mark.parametrize("scale", [0.5, 0.3])
@pytest.mark.parametrize("noise_seed", [1, 2, 3])
def test_registration_is_polished_densely(scale, noise_seed):
    """A registration (here from matches 1.5, 1 px off) is aligned by its corners, then
    densely, and the tracked points are seeded from that: on a smooth picture under
    sensor noise the corners alone leave 0.036-0.069 frame px, the dense polish
    0.013-0.023."""
    ref = smooth_texture(512)
    frame_from_ref = slanted(scale)
    prepared = prepare_reference(Reference("smooth", ref), TrackerConfig())
    clean = render(ref, frame_from_ref, (1280, 720)).astype(np.float32)
    noise = np.random.default_rng(noise_seed).normal(0, 2.0, clean.shape)
    gray = np.clip(clean + noise, 0, 255).astype(np.uint8)
    state = RefState()
    assert accept(context(), prepared, state, gray, apply(frame_from_ref, GRID) + [1.5, -1.0], GRID)
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    assert off_ref_px(state.ref_from_undistorted, frame_from_ref, q) * scale < 0.03  # frame px
    # the tracked points carry the polished homography's reference coordinates
    assert len(state.raw) >= TrackerConfig().min_tracked
    np.testing.assert_allclose(apply(state.ref_from_undistorted, state.raw.reshape(-1, 2).astype(np.float64)),
                               state.ref, atol=1e-3)


def test_registration_keeps_its_corners_where_the_polish_is_off(monkeypatch):
    """``TrackerConfig(polish=False)`` (the keyframe mode's setting) leaves the corner
    alignment as it is."""
    frame_from_ref = slanted(0.5)
    ctx, prepared = texture_context(TrackerConfig(polish=False))
    monkeypatch.setattr(align, "polish_dense", lambda *a: pytest.fail("polished although off"))
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    state = RefState()
    assert accept(ctx, prepared, state, gray, apply(frame_from_ref, GRID), GRID)
    assert len(state.raw) >= ctx.cfg.min_tracked


@pytest.mark.parametrize("path", ["keypoints", "hand-over"])
def test_points_seeded_without_an_alignment_are_confirmed_too(monkeypatch, path):
    """A registration whose alignment fails seeds its points from the keypoints'
    homography, a hand-over from the homography handed over; neither keeps points on
    something in front of the picture."""
    ctx, prepared = texture_context()
    frame_from_ref = slanted(0.5)
    gray = occluded_texture(frame_from_ref)
    if path == "keypoints":
        monkeypatch.setattr(search, "refine", lambda *a, **kw: False)
        state = RefState()
        assert accept(ctx, prepared, state, gray, apply(frame_from_ref, GRID), GRID)
        seeded = state.raw
    else:
        first: list[np.ndarray] = []
        monkeypatch.setattr(anchor, "track", lambda ctx, s, *a: first.append(s.raw.copy()) or 0)
        tracker = AnchorTracker(ctx.camera, ctx.p, [prepared])
        list(tracker.follow_on(prepared, np.linalg.inv(frame_from_ref), [(0, gray), (1, gray)]))
        seeded = first[0]
    assert off_the_blob(seeded)


@pytest.mark.parametrize("picture", [True, False])
def test_a_smeared_picture_of_alike_blobs_is_found_as_a_whole(picture):
    """Where SIFT around the gaze finds too few consistent matches (alike blobs, smeared by
    a turn), the reference is looked for as a whole picture: found at its true pose where
    it is, and not found on the bare wall."""
    ctx, chunk, prepared, gray, frame_from_ref, gaze = blob_context(picture, -27.0)
    state = RefState()
    by_keypoints = register(ctx, prepared, state, gray, FrameFeatures(ctx, gray, gaze).window())
    assert not by_keypoints and state.ref_from_undistorted is None
    found = find_whole(ctx, chunk, prepared, state, gray, gaze)
    assert bool(found) == picture and (state.ref_from_undistorted is not None) == picture
    if picture:
        corners = np.array([[0.0, 0.0], [384.0, 0.0], [384.0, 300.0], [0.0, 300.0], [192.0, 150.0]])
        assert off_ref_px(state.ref_from_undistorted, frame_from_ref, corners) < 0.01 * 384


@pytest.mark.parametrize("step, searched", [(-27.0, True), (-6.0, False)])
def test_the_whole_picture_search_is_made_only_in_a_smeared_view(monkeypatch, step, searched):
    """In a sharp view SIFT finds what can be found; the costlier whole-picture search is
    made where the view moves by ``whole_min_motion_px`` or more per frame."""
    ctx, chunk, prepared, gray, _, gaze = blob_context(True, step)
    calls = []
    monkeypatch.setattr(search, "find_whole", lambda *a: calls.append(a) or Estimate(None, 0, 0, "x"))
    search_reference(ctx, chunk, prepared, RefState(), gray, FrameFeatures(ctx, gray, gaze))
    assert len(calls) == int(searched)


@pytest.mark.parametrize("moved, found", [(0.05, True), (0.15, False)])
def test_a_reference_lost_under_someone_in_front_is_looked_for_where_it_was(monkeypatch, moved, found):
    """A reference lost while followed (someone stepped in front of it) is searched for with
    SIFT in the region where it was, where the whole-frame search misses it (a small
    picture among many): found there at its true pose once it is in view again, until the
    view has moved ``lost_motion_px`` or more since."""
    ctx, prepared = texture_context()
    gray = render(noise_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    chunk = followed_chunk(ctx, gray)
    chunk.gate.total = moved * 1280
    features = FrameFeatures(ctx, gray, None)
    monkeypatch.setattr(features, "orb", lambda: (np.zeros((0, 2)), np.zeros((0, 32), np.uint8)))
    was = np.linalg.inv(FOLLOWED_FRAME_FROM_REF) @ np.array([[1, 0, 6.0], [0, 1, -4.0], [0, 0, 1]])
    state = RefState(where_lost=was, motion_at_loss=0.0)
    est = search_reference(ctx, chunk, prepared, state, gray, features)
    assert bool(est) == found and (state.ref_from_undistorted is not None) == found
    assert state.where_lost is None  # found there, or the view has moved on from it
    if found:
        q = np.array([[100.0, 100.0], [400.0, 300.0]])
        assert off_ref_px(state.ref_from_undistorted, FOLLOWED_FRAME_FROM_REF, q) < 0.3


def test_whole_frame_search_works_at_a_1280_px_view_whatever_the_video(monkeypatch):
    """A 2560x1440 frame's ORB search runs on the frame reduced to 1280x720 (bounded work a
    frame), its keypoints reported in the frame's own pixels."""
    shapes: list[tuple[int, ...]] = []
    orb = search.detect_orb

    def spied(gray, *args):
        shapes.append(gray.shape)
        return orb(gray, *args)

    monkeypatch.setattr(search, "detect_orb", spied)
    frame = np.full((1440, 2560), 90, np.uint8)
    frame[400:912, 1000:1512] = noise_texture(512)
    pts, _ = FrameFeatures(context(CameraModel.ideal(2560, 1440)), frame, None).orb()
    assert shapes == [(720, 1280)] and len(pts) > 50
    assert (pts >= [996, 396]).all() and (pts <= [1515, 915]).all()


@pytest.mark.parametrize("in_view", [True, False])
def test_the_whole_frame_search_matches_exactly_only_where_the_screen_finds_the_reference(
        monkeypatch, in_view):
    """The hashed screen decides whether the exact match is made; where it is, the
    registration is the exact match's own, as if no screen had been made."""
    ctx, prepared = texture_context()
    gray = render(noise_texture(512) if in_view else noise_texture(512, seed=8), FOLLOWED_FRAME_FROM_REF,
                  (1280, 720))
    exact, accepted = [], []
    match = type(prepared.orb).match
    monkeypatch.setattr(type(prepared.orb), "match", lambda self, *a: exact.append(1) or match(self, *a))
    monkeypatch.setattr(search, "accept", lambda *a: accepted.append(a[4:]) or accept(*a))
    features, state = FrameFeatures(ctx, gray, None), RefState()
    est = search_orb(ctx, prepared, state, gray, features)
    assert bool(est) == in_view and len(exact) == int(in_view)
    if in_view:
        pts = features.orb()[0]
        q, t = match(prepared.orb, features.orb_signs(), ctx.cfg.orb_ratio)
        # what is accepted is the exact match's, not the screen's
        assert len(accepted) == 1
        np.testing.assert_array_equal(accepted[0][0], pts[q])
        np.testing.assert_array_equal(accepted[0][1], prepared.orb.points[t])
        alone = RefState()
        assert accept(ctx, prepared, alone, gray, pts[q], prepared.orb.points[t])
        np.testing.assert_array_equal(state.ref_from_undistorted, alone.ref_from_undistorted)
        assert off_ref_px(state.ref_from_undistorted, FOLLOWED_FRAME_FROM_REF, GRID) < 0.3
