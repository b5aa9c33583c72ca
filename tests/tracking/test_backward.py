"""Following a reference backwards (gazemap.tracking.backward): through frames where a
newly found one was missed, and settling the frames tracked between two registrations."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from gazemap.tracking import backward
from gazemap.tracking.backward import backfill, settle_back
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.state import LOST, REGISTERED, TRACKED, RefState

from .scenes import (
    FOLLOWED_FRAME_FROM_REF,
    chunk_with,
    half_hidden,
    off_ref_px,
    settle_scene,
    texture_context,
)


@pytest.mark.parametrize("points, filled", [(16, 3), (8, 0)])
def test_backfill_follows_a_half_hidden_picture_on_its_tracked_points(monkeypatch, points, filled):
    """Following a newly found reference back, tracking keeps too few points to count as
    strong (a person in front) and the alignment fails: with at least ``min_kept`` points
    the earlier frames are still located on them, as forward tracking keeps them."""
    ctx, prepared = texture_context()
    monkeypatch.setattr(backward, "track", lambda *a: points)
    monkeypatch.setattr(backward, "realign", lambda *a: False)
    state = RefState(ref_from_undistorted=np.linalg.inv(FOLLOWED_FRAME_FROM_REF),
                     raw=np.zeros((points, 1, 2), np.float32), ref=np.zeros((points, 2)))
    frames = deque([np.zeros((720, 1280), np.uint8)] * 4, maxlen=31)
    hs = np.full((4, 3, 3), np.nan)
    st = np.array([LOST, LOST, LOST, REGISTERED], np.int8)
    done = backfill(ctx, chunk_with(ctx, 4), prepared, state, 3, frames, hs, st, np.zeros(4, np.int32))
    assert done == [2, 1, 0][:filled]
    assert (st[:3] == TRACKED).sum() == filled == np.isfinite(hs[:3]).all(axis=(1, 2)).sum()


@pytest.mark.parametrize("coast, filled", [(True, [3, 2, 1, 0]), (False, [3])])
def test_backfill_follows_a_half_hidden_picture_back_by_its_blocks_in_view(monkeypatch, coast, filled):
    """A reference found in frame 4 is followed back: tracking holds into frame 3 and then
    fails (60 % of the picture hidden), and so does every alignment.  The blocks in view,
    looked for where the view's motion (6 px a frame) puts them, fill frames 2, 1 and 0
    at their true poses; with ``coast`` off backfill stops at frame 3."""
    ctx, prepared = texture_context(TrackerConfig(coast=coast))
    poses = [np.array([[1.0, 0.0, 6.0 * j], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ FOLLOWED_FRAME_FROM_REF
             for j in range(5)]
    frames = deque([half_hidden(pose, 0.6) for pose in poses], maxlen=31)
    calls = []

    def track(ctx, state, *a):  # into frame 3 at its true pose, then nothing holds
        calls.append(a)
        if len(calls) == 1:
            state.ref_from_undistorted = np.linalg.inv(poses[3])
            return TrackerConfig().min_tracked
        return 0

    monkeypatch.setattr(backward, "track", track)
    monkeypatch.setattr(backward, "realign", lambda *a: False)
    raw = np.zeros((30, 1, 2), np.float32)
    state = RefState(ref_from_undistorted=np.linalg.inv(poses[4]), raw=raw, ref=np.zeros((30, 2)))
    hs = np.full((5, 3, 3), np.nan)
    st = np.array([LOST, LOST, LOST, LOST, REGISTERED], np.int8)
    chunk = chunk_with(ctx, 5, np.array([6.0, 0.0]), 5)
    done = backfill(ctx, chunk, prepared, state, 4, frames, hs, st, np.zeros(5, np.int32))
    assert done == filled
    q = np.array([[400.0, 100.0], [256.0, 256.0]])
    for j in filled:
        assert off_ref_px(hs[j], poses[j], q) < 0.5


@pytest.mark.parametrize("start", [0, 2])
def test_frames_tracked_between_registrations_are_settled_back(start):
    """Where the registration of frame 5 finds the reference off where tracking had it (its
    points lost in a fast turn, so no tracked estimate to compare), it is followed back from
    there and each frame tracked since the previous registration is put between the two
    estimates, the nearer registration weighing more (weights growing with the square of
    the distance): the slid frames come within 0.3 px of that blend, nearer the truth."""
    ctx, chunk, prepared, state, history, hs, st, poses = settle_scene(start)
    before = hs.copy()
    moved = settle_back(ctx, chunk, prepared, state, 5, history, hs, st)
    assert moved == list(range(4, start, -1))
    q = np.array([[256.0, 256.0]])
    for j in range(start + 1, 5):
        err = off_ref_px(hs[j], poses[j], q)
        w = (j - start) ** 2 / ((j - start) ** 2 + (5 - j) ** 2)
        assert abs(err - (1 - w) * 2.0 * (j - start)) < 0.3
        assert off_ref_px(before[j], poses[j], q) == pytest.approx(2.0 * (j - start))
    assert np.array_equal(hs[[start, 5]], before[[start, 5]])


@pytest.mark.parametrize("case", ["agreed", "no registration before", "slow view"])
def test_frames_are_not_settled_back_where_tracking_agreed_or_nothing_anchors_them(case):
    """Tracking put frame 5 where its registration did (within ``settle_min_px``), the
    frames before were found without a registration to start from, or the view moved less
    than ``settle_min_motion_px`` a frame (no smear for points to slide in): nothing is moved."""
    ctx, chunk, prepared, state, history, hs, st, _ = settle_scene(0, 30.0 if case == "slow view" else 40.0)
    if case == "agreed":
        shift = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        state.predicted = state.ref_from_undistorted @ shift
    else:
        st[0] = LOST
    before = hs.copy()
    assert settle_back(ctx, chunk, prepared, state, 5, history, hs, st) == []
    assert np.array_equal(hs, before)


def test_frames_before_where_following_back_failed_are_slid_by_their_share(monkeypatch):
    """Following back from frame 5 holds into frames 4 and 3 and then fails: frames 4 and 3
    are blended as before, and frames 1 and 2 are slid on the reference by 1/3 and 2/3 of
    the correction frame 3 got (there 6 * 9/13 px of its 6), within 0.3 px."""
    ctx, chunk, prepared, state, history, hs, st, poses = settle_scene(0)
    track, calls = backward.track, []

    def failing_third(*a):
        calls.append(a)
        return 0 if len(calls) == 3 else track(*a)

    monkeypatch.setattr(backward, "track", failing_third)
    assert settle_back(ctx, chunk, prepared, state, 5, history, hs, st) == [4, 3, 1, 2]
    q = np.array([[256.0, 256.0]])
    fixed_at_3 = 6.0 * 9 / 13
    for j in (1, 2):
        err = off_ref_px(hs[j], poses[j], q)
        assert abs(err - (2.0 * j - j / 3 * fixed_at_3)) < 0.3
