"""The camera's turn between two frames, from the whole view (``gazemap.tracking.turn``),
and following a newly found picture back through a fast turn by it."""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.geometry import apply
from gazemap.references import Reference
from gazemap.tracking import backward
from gazemap.tracking.backward import backfill, turned_back
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.points import track
from gazemap.tracking.prepared import PreparedReference, prepare_reference
from gazemap.tracking.state import LOST, REGISTERED, TRACKED, Context, RefState
from gazemap.tracking.turn import rotation_from_rays, turn_between

from .scenes import chunk_with, context

CAMERA = CameraModel.ideal(1280, 720)
K = CAMERA.camera_matrix
WALL = (2400, 1400)  # the wall's picture, seen from the camera's start by KC
KC = K + np.array([[0, 0, (WALL[0] - 1280) / 2], [0, 0, (WALL[1] - 720) / 2], [0, 0, 0]])
SUPER = 2


def _turned(yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """``camera_from_world`` of a camera turned by these angles (deg)."""
    r, _ = cv2.Rodrigues(np.radians([pitch_deg, yaw_deg, roll_deg]))
    return r


def _noise(size: tuple[int, int], seed: int, blur: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (size[1], size[0])).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), blur) * 4 - 384, 0, 255).astype(np.uint8)


def _wall(picture: np.ndarray | None = None, at: tuple[int, int] = (0, 0)) -> np.ndarray:
    wall = _noise(WALL, 5, 4.0)
    if picture is not None:
        h, w = picture.shape
        wall[at[1]:at[1] + h, at[0]:at[0] + w] = picture
    return wall


def _view(wall: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wall (the plane at infinity: only turns move it) seen by a camera turned by
    ``rotation``, area-sampled; and ``frame_from_wall``."""
    frame_from_wall = K @ rotation @ np.linalg.inv(KC)
    c = (SUPER - 1) / 2
    up = np.array([[SUPER, 0, c], [0, SUPER, c], [0, 0, 1.0]])
    big = cv2.warpPerspective(wall, up @ frame_from_wall, (1280 * SUPER, 720 * SUPER),
                              flags=cv2.INTER_LINEAR, borderValue=(90,))
    return cv2.resize(big, (1280, 720), interpolation=cv2.INTER_AREA), frame_from_wall


def test_rotation_from_rays_is_the_rotation_that_took_them():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(50, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    r = _turned(7.0, -3.0, 2.0)
    assert np.abs(rotation_from_rays(a, a @ r.T) - r).max() < 1e-12
    r2 = _turned(-20.0, 5.0, 0.0)  # several sets of rays at once, each its own rotation
    both = rotation_from_rays(np.stack([a[:25], a[25:]]), np.stack([a[:25] @ r.T, a[25:] @ r2.T]))
    assert np.abs(both[0] - r).max() < 1e-12 and np.abs(both[1] - r2).max() < 1e-12


@pytest.mark.parametrize("yaw, pitch, guess", [(4.0, 0.0, (70.0, 0.0)), (-2.5, 1.5, (-40.0, -20.0)),
                                               (0.3, 0.0, (0.0, 0.0))])
@pytest.mark.parametrize("someone_in_front", [False, True])
def test_turn_between_frames_is_the_homography_of_the_camera_turn(yaw, pitch, guess, someone_in_front):
    """Two views of a textured wall from a camera turned between them: the turn's
    homography of pixels is found to 0.1 px at the frame's corners (guessed only roughly
    by the view's motion), also where a fifth of the later view is something moving on
    its own (someone walking past)."""
    wall = _wall()
    a, frame_a = _view(wall, _turned(10.0))
    b, frame_b = _view(wall, _turned(10.0 + yaw, pitch))
    if someone_in_front:
        b[200:520, 500:780] = _noise((280, 320), 9, 3.0)
    got = turn_between(CAMERA, K, a, b, np.array(guess), TrackerConfig())
    assert got is not None
    corners = np.array([[0.0, 0.0], [1279.0, 0.0], [1279.0, 719.0], [0.0, 719.0]])
    true_b_from_a = frame_b @ np.linalg.inv(frame_a)
    assert np.linalg.norm(apply(got, corners) - apply(true_b_from_a, corners), axis=1).max() < 0.1


def test_no_turn_is_found_in_a_view_with_nothing_to_follow():
    flat = np.full((720, 1280), 120, np.uint8)
    assert turn_between(CAMERA, K, flat, flat, np.zeros(2), TrackerConfig()) is None


def _picture_context(cfg: TrackerConfig) -> tuple[Context, PreparedReference, np.ndarray]:
    picture = _noise((512, 512), 3, 3.0)
    return context(CAMERA, cfg), prepare_reference(Reference("tex", picture), cfg), picture


def _turning_backfill(monkeypatch, cfg: TrackerConfig, at: tuple[int, int], track):
    """Follow the picture back from frame 4 through a turn of 5 degrees (~115 px) a
    frame, its own tracking replaced by ``track(state, j, truth)``; returns the frames
    filled, the homographies, the statuses and the true homographies."""
    ctx, prepared, picture = _picture_context(cfg)
    wall = _wall(picture, at)
    wall_from_ref = np.array([[1.0, 0, at[0]], [0, 1.0, at[1]], [0, 0, 1.0]])
    views = [_view(wall, _turned(5.0 * j)) for j in range(5)]
    frames = deque([v[0] for v in views], maxlen=31)
    truth = [np.linalg.inv(v[1] @ wall_from_ref) for v in views]  # ref_from_undistorted
    calls = []

    def tracked(ctx, state, *a):
        calls.append(a)
        return track(state, 4 - len(calls), truth)

    monkeypatch.setattr(backward, "track", tracked)
    monkeypatch.setattr(backward, "realign", lambda *a: False)
    gx, gy = np.meshgrid(np.linspace(10, 500, 10), np.linspace(10, 500, 10))
    ref_xy = np.column_stack([gx.ravel(), gy.ravel()])
    raw = apply(np.linalg.inv(truth[4]), ref_xy).astype(np.float32).reshape(-1, 1, 2)
    state = RefState(ref_from_undistorted=truth[4], raw=raw, ref=ref_xy)
    hs = np.full((5, 3, 3), np.nan)
    st = np.array([LOST, LOST, LOST, LOST, REGISTERED], np.int8)
    chunk = chunk_with(ctx, 5, np.array([120.0, 0.0]), 5)
    done = backfill(ctx, chunk, prepared, state, 4, frames, hs, st, np.zeros(5, np.int32))
    return done, hs, st, truth


def _off(h: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance of the picture's points in view from where ``h`` puts them (ref px)."""
    gx, gy = np.meshgrid(np.linspace(10, 500, 10), np.linspace(10, 500, 10))
    ref_xy = np.column_stack([gx.ravel(), gy.ravel()])
    seen = apply(np.linalg.inv(truth), ref_xy)
    in_view = ((seen >= 0) & (seen < [1280, 720])).all(axis=1)
    return float(np.linalg.norm(apply(h, seen[in_view]) - ref_xy[in_view], axis=1).max())


@pytest.mark.parametrize("turn_min_motion_px, turn_fallback_motion_px, at, filled", [
    (44.8, 25.6, (1000, 450), [3, 2, 1, 0]),  # in view all the way back
    (1280.0, 1280.0, (1000, 450), []),  # the turn not used: nothing else holds in the smear
    (1280.0, 25.6, (1000, 450), [3, 2, 1, 0]),  # a slower view: the turn where all else fails
    (44.8, 25.6, (100, 450), [3, 2, 1]),  # frame 0 shows a sliver: 10 of the 100 points
])
def test_backfill_places_the_picture_by_the_view_turn_through_a_fast_turn(
        monkeypatch, turn_min_motion_px, turn_fallback_motion_px, at, filled):
    """A picture found in frame 4 after a fast turn: its own points are lost in the
    smear (tracking fails, and so does aligning it from where they put it), but the
    turn of the whole view places it in the frames before at its true pose, back until
    the turn carries it out of view."""
    cfg = TrackerConfig(turn_min_motion_px=turn_min_motion_px,
                        turn_fallback_motion_px=turn_fallback_motion_px, coast=False)
    done, hs, st, truth = _turning_backfill(monkeypatch, cfg, at, lambda state, j, truth: 0)
    assert done == filled
    assert (st[:4] == TRACKED).sum() == len(filled)
    for j in filled:
        assert _off(hs[j], truth[j]) < 0.3


@pytest.mark.parametrize("shift, kept", [(0.5, True), (6.0, False)])
def test_tracking_that_holds_and_agrees_with_the_turn_stands(monkeypatch, shift, kept):
    """Where tracking the picture's own points holds, its homography stands if it puts
    the picture within ``turn_agree_px`` of where the turn does (it also sees a step of
    the head, which a turn does not), and gives way to the turn where it is farther off."""
    cfg = TrackerConfig(coast=False)
    by_tracking = {}

    def track(state, j, truth):
        move = np.array([[1.0, 0.0, shift], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        # the picture ``shift`` px off in the frame
        state.ref_from_undistorted = by_tracking[j] = truth[j] @ move
        return cfg.min_tracked

    done, hs, st, truth = _turning_backfill(monkeypatch, cfg, (1000, 450), track)
    assert done == [3, 2, 1, 0]
    for j in done:
        if kept:
            assert np.array_equal(hs[j], by_tracking[j])
        else:
            assert _off(hs[j], truth[j]) < 0.3


def test_points_placed_by_the_turn_are_followed_on_from_that_frame():
    """The turn places the picture's points in the frame it is followed back into, some
    of them out of view; a block step before had left them followed from the later
    frame (its ``origin``).  From then on they are followed from this frame: tracking
    on into the frame before runs on the points as placed (held-aside seed-7 crowd
    stopped here with OpenCV's assertion on point counts that did not match)."""
    cfg = TrackerConfig(coast=False)
    ctx, prepared, picture = _picture_context(cfg)
    at = (100, 450)
    wall = _wall(picture, at)
    wall_from_ref = np.array([[1.0, 0, at[0]], [0, 1.0, at[1]], [0, 0, 1.0]])
    views = [_view(wall, _turned(5.0 * j)) for j in range(5)]
    frames = [v[0] for v in views]
    truth = [np.linalg.inv(v[1] @ wall_from_ref) for v in views]
    chunk = chunk_with(ctx, 0, np.array([120.0, 0.0]), 5)
    gx, gy = np.meshgrid(np.linspace(10, 500, 10), np.linspace(10, 500, 10))
    ref_xy = np.column_stack([gx.ravel(), gy.ravel()])
    raw = apply(np.linalg.inv(truth[3]), ref_xy).astype(np.float32).reshape(-1, 1, 2)
    back = RefState(ref_from_undistorted=truth[3], raw=raw, ref=ref_xy, velocity=np.zeros_like(raw),
                    origin=raw.copy(), origin_gray=frames[3])
    turned = turned_back(ctx, chunk, prepared, back, 2, frames, truth[3], 2, back.saved(), 0, 0.035)
    assert turned is True and back.origin is None and len(back.raw) == len(back.ref) == 70
    assert _off(back.ref_from_undistorted, truth[2]) < 0.3
    count = track(ctx, back, frames[2], frames[1], prepared)
    assert len(back.raw) == len(back.ref) and count <= len(back.raw)
