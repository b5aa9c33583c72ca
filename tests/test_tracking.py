"""The default tracker's sub-pixel steps, on frames rendered with known homographies."""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.mapping.occlusion import ReferencePyramid
from gazemap.references import Reference
from gazemap.tracking.anchor import (
    LOST,
    REGISTERED,
    TRACKED,
    AnchorTracker,
    MotionGate,
    PreparedReference,
    _Searches,
    _State,
    prepare_reference,
)
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.homography import Estimate, apply

SUPER = 4  # supersampling of the rendered frame


def _texture(size: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (size, size)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 3.0) * 4 - 384, 0, 255).astype(np.uint8)


def _render(ref: np.ndarray, frame_from_ref: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The reference seen through ``frame_from_ref``, area-sampled (no aliasing): drawn at
    SUPER times the size (frame pixel x is super pixel SUPER x + (SUPER - 1) / 2)."""
    c = (SUPER - 1) / 2
    up = np.array([[SUPER, 0, c], [0, SUPER, c], [0, 0, 1.0]])
    big = cv2.warpPerspective(ref, up @ frame_from_ref, (size[0] * SUPER, size[1] * SUPER),
                              flags=cv2.INTER_LINEAR, borderValue=(90,))
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)


def _slanted(scale: float) -> np.ndarray:
    """``frame_from_ref`` of the texture at ``scale``, slightly rotated and slanted."""
    return np.array([[scale, 0.02 * scale, 300.0], [-0.01 * scale, scale, 150.0], [2e-5, 1e-5, 1.0]])


@pytest.mark.parametrize("scale", [0.8, 0.4, 0.22])  # pyramid levels 0, 1 and 2
def test_refinement_is_unbiased_at_every_pyramid_level(scale):
    ref = _texture(512)
    frame_from_ref = _slanted(scale)
    camera = CameraModel.ideal(1280, 720)
    p = camera.undistorted_camera_matrix(1.0)
    gray = _render(ref, frame_from_ref, (1280, 720))
    prepared = prepare_reference(Reference("tex", ref), TrackerConfig())
    tracker = AnchorTracker(camera, p, [prepared])
    truth = np.linalg.inv(frame_from_ref)
    nudge = np.array([[1, 0, 1.5], [0, 1, -1.0], [0, 0, 1.0]])  # 1.5, 1 px off in the frame
    state = _State(h=truth @ nudge)
    assert tracker._refine(prepared, state, gray)
    centre, off = np.array([[256.0, 256.0]]), np.array([[100.0, 100.0], [400.0, 400.0]])
    err = [np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q, axis=1) for q in (centre, off)]
    # ref px; reading pyramid level L as if its pixels were area means shifts the whole
    # reference by (2^L - 1) / 2 px: 0.5 at level 1, 1.5 at level 2
    assert err[0].max() < 0.15
    assert err[1].max() < 0.5


@pytest.mark.parametrize("scale", [0.8, 0.4])
def test_dense_alignment_is_unbiased(scale):
    """The dense (ECC) alignment, used for smeared frames and where corners slide along
    edges: its correspondences sit on whole crop pixels, so their reference coordinates
    are read where their frame positions are (a grid at fractional positions read the
    maps one pixel early: up to 2.5 reference px off at scale 0.4)."""
    ref = _texture(512)
    frame_from_ref = _slanted(scale)
    tracker, prepared = _texture_tracker()
    gray = _render(ref, frame_from_ref, (1280, 720))
    truth = np.linalg.inv(frame_from_ref)
    state = _State(h=truth @ np.array([[1, 0, 0.6], [0, 1, -0.4], [0, 0, 1.0]]))
    assert tracker._refine(prepared, state, gray, levels=3, blur=np.zeros(2))  # ECC only
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    err = np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q, axis=1)
    assert err.max() < 0.1 / scale  # within a tenth of a frame pixel


def _smooth_texture(size: int, seed: int = 5) -> np.ndarray:
    """A dark, smooth, low-contrast picture (few and weak corners), like the retina."""
    rng = np.random.default_rng(seed)
    n = cv2.GaussianBlur(rng.uniform(0, 255, (size, size)).astype(np.float32), (0, 0), 10.0)
    return np.clip(60 + 12 * (n - n.mean()) / n.std(), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("scale", [0.5, 0.3])
@pytest.mark.parametrize("noise_seed", [1, 2, 3])
def test_registration_is_polished_densely(scale, noise_seed):
    """A registration (here from matches 1.5, 1 px off) is aligned by its corners, then
    densely, and the tracked points are seeded from that: on a smooth picture under
    sensor noise the corners alone leave 0.036-0.069 frame px, the dense polish
    0.013-0.023."""
    ref = _smooth_texture(512)
    frame_from_ref = _slanted(scale)
    camera = CameraModel.ideal(1280, 720)
    prepared = prepare_reference(Reference("smooth", ref), TrackerConfig())
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared])
    clean = _render(ref, frame_from_ref, (1280, 720)).astype(np.float32)
    noise = np.random.default_rng(noise_seed).normal(0, 2.0, clean.shape)
    gray = np.clip(clean + noise, 0, 255).astype(np.uint8)
    ref_pts = np.array([[x, y] for x in range(40, 480, 55) for y in range(40, 480, 55)], np.float64)
    frame_pts = apply(frame_from_ref, ref_pts) + [1.5, -1.0]
    state = _State()
    assert tracker._accept(prepared, state, gray, frame_pts, ref_pts)
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    err_frame_px = np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q, axis=1) * scale
    assert err_frame_px.max() < 0.03
    # the tracked points carry the polished homography's reference coordinates
    assert len(state.raw) >= TrackerConfig().min_tracked
    np.testing.assert_allclose(apply(state.h, state.raw.reshape(-1, 2).astype(np.float64)), state.ref,
                               atol=1e-3)


def test_registration_keeps_its_corners_where_the_polish_is_off(monkeypatch):
    """``TrackerConfig(polish=False)`` (the keyframe mode's setting) leaves the corner
    alignment as it is."""
    frame_from_ref = _slanted(0.5)
    camera = CameraModel.ideal(1280, 720)
    config = TrackerConfig(polish=False)
    prepared = prepare_reference(Reference("tex", _texture(512)), config)
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared], config)
    monkeypatch.setattr(tracker, "_polish", lambda *a: pytest.fail("polished although off"))
    gray = _render(_texture(512), frame_from_ref, (1280, 720))
    ref_pts = np.array([[x, y] for x in range(40, 480, 55) for y in range(40, 480, 55)], np.float64)
    state = _State()
    assert tracker._accept(prepared, state, gray, apply(frame_from_ref, ref_pts), ref_pts)
    assert len(state.raw) >= config.min_tracked


def _occluded_texture(frame_from_ref: np.ndarray) -> np.ndarray:
    """``_texture(512)`` rendered at ``frame_from_ref`` with a small textured blob in front
    of it at x 380-410, y 200-240 (too small to spoil a dense alignment)."""
    gray = _render(_texture(512), frame_from_ref, (1280, 720))
    noise = np.random.default_rng(7).uniform(0, 255, (40, 30)).astype(np.float32)
    blob = cv2.GaussianBlur(noise, (0, 0), 1.5)
    gray[200:240, 380:410] = np.clip((blob - blob.mean()) * 3 + 120, 0, 255).astype(np.uint8)
    return gray


def _off_the_blob(raw: np.ndarray) -> bool:
    x, y = raw.reshape(-1, 2).T
    return len(x) >= 100 and not np.any((x >= 378) & (x < 412) & (y >= 198) & (y < 242))


@pytest.mark.parametrize("corners", [True, False])
def test_points_seeded_on_something_in_front_are_dropped(monkeypatch, corners):
    """After a dense alignment the tracked points are seeded on the frame: after the
    corners' alignment, polished, or where the corners fail (the dense fallback).  Those
    on a small occluder are dropped, as the warped reference does not confirm them (6 of
    160 lie on it without the check)."""
    tracker, prepared = _texture_tracker()
    if not corners:
        monkeypatch.setattr(tracker, "_align_corners", lambda *a: False)
    frame_from_ref = _slanted(0.5)
    gray = _occluded_texture(frame_from_ref)
    state = _State(h=np.linalg.inv(frame_from_ref) @ np.array([[1, 0, 1.5], [0, 1, -1.0], [0, 0, 1.0]]))
    assert tracker._refine(prepared, state, gray, polish=True)
    assert _off_the_blob(state.raw)


@pytest.mark.parametrize("path", ["keypoints", "hand-over"])
def test_points_seeded_without_an_alignment_are_confirmed_too(monkeypatch, path):
    """A registration whose alignment fails seeds its points from the keypoints'
    homography, a hand-over from the homography handed over; neither keeps points on
    something in front of the picture."""
    tracker, prepared = _texture_tracker()
    frame_from_ref = _slanted(0.5)
    gray = _occluded_texture(frame_from_ref)
    if path == "keypoints":
        monkeypatch.setattr(tracker, "_refine", lambda *a, **kw: False)
        ref_pts = np.array([[x, y] for x in range(40, 480, 55) for y in range(40, 480, 55)], np.float64)
        state = _State()
        assert tracker._accept(prepared, state, gray, apply(frame_from_ref, ref_pts), ref_pts)
        seeded = state.raw
    else:
        first: list[np.ndarray] = []
        monkeypatch.setattr(tracker, "_track", lambda s, *a: first.append(s.raw.copy()) or 0)
        list(tracker.follow_on(prepared, np.linalg.inv(frame_from_ref), [(0, gray), (1, gray)]))
        seeded = first[0]
    assert _off_the_blob(seeded)


def test_reference_pyramid_samples_where_asked():
    ramp = np.tile(np.arange(256, dtype=np.float32), (64, 1)).astype(np.uint8)
    pyramid = ReferencePyramid(ramp)
    xy = np.array([[40.0, 30.0], [101.0, 20.0], [180.5, 33.0]])
    for scale in (1.0, 2.0, 4.0, 8.0):
        np.testing.assert_allclose(pyramid.sample(xy, scale), xy[:, 0], atol=0.05)


FOLLOWED_FRAME_FROM_REF = np.array([[0.4, 0.01, 400.0], [-0.004, 0.4, 200.0], [1e-5, 0.0, 1.0]])


def _texture_tracker() -> tuple[AnchorTracker, PreparedReference]:
    """A tracker of ``_texture(512)`` for an ideal 1280x720 camera, and the prepared texture."""
    camera = CameraModel.ideal(1280, 720)
    prepared = prepare_reference(Reference("tex", _texture(512)), TrackerConfig())
    return AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared]), prepared


def _weak_state_step(gray: np.ndarray, monkeypatch) -> tuple[tuple[int, int], _State]:
    """One step of a tracker that follows the texture at ``FOLLOWED_FRAME_FROM_REF``
    (1.5, 1 px off, no tracked points left) in ``gray``, where keypoint registration fails."""
    tracker, prepared = _texture_tracker()
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    monkeypatch.setattr(tracker, "_anchor", lambda *a: Estimate(None, 0, 0, "too few matches"))
    truth = np.linalg.inv(FOLLOWED_FRAME_FROM_REF)
    state = _State(h=truth @ np.array([[1, 0, 1.5], [0, 1, -1.0], [0, 0, 1.0]]), since_anchor=3)
    step = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    return step, state


def test_followed_reference_is_aligned_to_itself_where_keypoints_fail(monkeypatch):
    frame_from_ref = FOLLOWED_FRAME_FROM_REF
    gray = _render(_texture(512), frame_from_ref, (1280, 720))
    (status, count), state = _weak_state_step(gray, monkeypatch)
    # without the alignment in place the reference is dropped and found again by a
    # whole-frame search (REGISTERED)
    assert status == TRACKED and count >= TrackerConfig().min_inliers
    q = np.array([[256.0, 256.0]])
    assert np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q) < 0.15
    assert state.since_anchor == 0 and state.origin_gray is gray  # followed from here on
    assert len(state.origin) == len(state.raw) == count


def test_reference_gone_from_view_is_not_aligned_in_place(monkeypatch):
    (status, count), state = _weak_state_step(np.full((720, 1280), 90, np.uint8), monkeypatch)
    assert (status, count) == (LOST, 0) and state.h is None


def test_follow_on_follows_a_moving_reference_until_it_is_gone(monkeypatch):
    """A texture moving 3 px per frame across 14 frames (past one anchor interval), then a
    frame without it: followed in every textured frame after the first, at its true
    pose, aligned to the reference at the anchor interval and where tracking fails, and
    no frame read past the one without it."""
    ref = _texture(512)
    tracker, prepared = _texture_tracker()
    poses = [FOLLOWED_FRAME_FROM_REF + np.array([[0, 0, 3.0 * i], [0, 0, -1.0 * i], [0, 0, 0]])
             for i in range(14)]
    frames = [(i, _render(ref, pose, (1280, 720))) for i, pose in enumerate(poses)]
    blank = np.full((720, 1280), 90, np.uint8)
    frames += [(14, blank), (15, frames[13][1])]
    read: list[int] = []

    def reading():
        for index, frame in frames:
            read.append(index)
            yield index, frame

    aligned_at: list[int] = []
    snapped_at: list[int] = []
    align, snap = tracker._align_in_place, tracker._snap_tracked

    def spy(prepared_ref, state, gray, **kw):
        aligned_at.append(next(i for i, f in frames if f is gray))
        return align(prepared_ref, state, gray, **kw)

    def snap_spy(prepared_ref, state, gray):
        snapped_at.append(next(i for i, f in frames if f is gray))
        return snap(prepared_ref, state, gray)

    monkeypatch.setattr(tracker, "_align_in_place", spy)
    monkeypatch.setattr(tracker, "_snap_tracked", snap_spy)
    followed = list(tracker.follow_on(prepared, np.linalg.inv(poses[0]), reading()))
    assert [f[0] for f in followed] == list(range(1, 14))
    interval = TrackerConfig().anchor_interval
    assert aligned_at == [interval, 14]
    assert snapped_at == [i for i in range(1, 14) if i != interval]  # every tracked frame, as in a chunk
    assert read == list(range(15))
    q = np.array([[256.0, 256.0], [100.0, 400.0]])
    for (_, gray, h, count, _), pose, (_, frame) in zip(followed, poses[1:], frames[1:14], strict=True):
        assert gray is frame
        assert count >= TrackerConfig().min_tracked
        assert np.linalg.norm(apply(h, apply(pose, q)) - q, axis=1).max() < 0.05  # ref px


def _drifted_view(texture, noise_seed: int = 1, scale: float = 0.5
                  ) -> tuple[AnchorTracker, PreparedReference, np.ndarray, np.ndarray, np.ndarray, _State]:
    """A tracker, the prepared ``texture(512)``, its ``frame_from_ref``, a frame of it in
    a corner of the view where vignetting shades the picture (with sensor noise), the
    true frame points of its tracked points, and a tracked state whose points have
    drifted (0.4, 0.3 px one way and 0.3 px of noise)."""
    ref = texture(512)
    frame_from_ref = _slanted(scale)
    frame_from_ref[:2, 2] = 80.0, 60.0
    camera = CameraModel.ideal(1280, 720)
    prepared = prepare_reference(Reference("pic", ref), TrackerConfig())
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared])
    yy, xx = np.mgrid[0:720, 0:1280]
    vignette = 1 - 0.35 * ((xx - 640) ** 2 + (yy - 360) ** 2) / (640**2 + 360**2)
    rng = np.random.default_rng(noise_seed)
    shaded = _render(ref, frame_from_ref, (1280, 720)) * vignette + rng.normal(0, 2.0, (720, 1280))
    gray = cv2.GaussianBlur(np.clip(shaded, 0, 255).astype(np.uint8), (0, 0), 0.5)
    ref_pts = np.array([[x, y] for x in range(30, 490, 30) for y in range(30, 490, 30)], np.float64)
    raw = apply(frame_from_ref, ref_pts) + [0.4, -0.3] + rng.normal(0, 0.3, ref_pts.shape)
    h = cv2.findHomography(raw, ref_pts)[0]
    state = _State(h=h, raw=raw.astype(np.float32).reshape(-1, 1, 2), ref=ref_pts)
    return tracker, prepared, frame_from_ref, gray, raw, state


def _off_px(state: _State, frame_from_ref: np.ndarray) -> float:
    """Largest distance (frame px) of four points of the picture from their true place."""
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    return float(np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q, axis=1).max() * 0.5)


@pytest.mark.parametrize(("texture", "bound"), [(_smooth_texture, 0.15), (_texture, 0.01)])
def test_tracked_homography_is_snapped_to_the_reference(texture, bound):
    """A tracked frame whose points have drifted gets its homography from those points
    aligned to the reference itself: from 0.55 frame px off to within 0.08-0.12 (smooth
    picture) and 0.005 (textured); without the high-pass 0.31 and 0.017."""
    tracker, prepared, frame_from_ref, gray, raw, state = _drifted_view(texture)
    before = _off_px(state, frame_from_ref)
    tracker._snap(prepared, state, gray, tracker._warp_reference(prepared, state.h, gray))
    assert before > 0.4 and _off_px(state, frame_from_ref) < bound  # frame px
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)  # followed on as they were


@pytest.mark.parametrize("noise_seed", [1, 2, 3])
@pytest.mark.parametrize(("texture", "bound"), [(_smooth_texture, 0.09), (_texture, 0.06)])
def test_tracked_homography_is_aligned_densely(texture, bound, noise_seed):
    """The same frame aligned densely from the tracked homography, the vignetting's
    shading divided out: the smooth picture 0.06-0.07 frame px off where its corners leave
    0.08-0.12 (and 0.23-0.26 without dividing the shading out); the textured one 0.01-0.04,
    where its many corners do better (0.005). The tracked points are followed on as they
    were."""
    tracker, prepared, frame_from_ref, gray, raw, state = _drifted_view(texture, noise_seed)
    assert tracker._snap_dense(prepared, state, tracker._warp_reference(prepared, state.h, gray))
    assert _off_px(state, frame_from_ref) < bound
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)


@pytest.mark.parametrize("texture", [_smooth_texture, _texture])
def test_dense_alignment_of_a_picture_filling_the_view_works_on_a_bounded_image(texture, monkeypatch):
    """A picture 620 px wide in view (385k crop pixels) is aligned on the crop reduced to
    ``dense_max_px`` (131k), and lands within 0.1 % of its width; ECC never sees more."""
    seen: list[int] = []
    ecc = cv2.findTransformECC

    def counted(template, image, *args):
        seen.append(template.size)
        return ecc(template, image, *args)

    monkeypatch.setattr(cv2, "findTransformECC", counted)
    tracker, prepared, frame_from_ref, gray, raw, state = _drifted_view(texture, 1, scale=1.2)
    view = tracker._warp_reference(prepared, state.h, gray)
    assert view[1].size > 2.5 * tracker.cfg.dense_max_px
    assert tracker._snap_dense(prepared, state, view)
    assert seen and max(seen) <= tracker.cfg.dense_max_px
    assert _off_px(state, frame_from_ref) < 0.001 * 512 * 1.2  # frame px
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)


def test_dense_alignment_of_a_tracked_frame_fails_where_someone_is_in_front():
    """Where a third of the picture is hidden the warped reference does not correlate
    with the frame well enough: the tracked homography is left for the corner snap."""
    tracker, prepared, frame_from_ref, gray, _, state = _drifted_view(_smooth_texture)
    hidden = gray.copy()
    corners = apply(frame_from_ref, np.array([[0.0, 0.0], [511.0, 511.0]]))
    (x0, y0), (x1, y1) = corners.astype(int)
    hidden[y0:y1, x0:x0 + (x1 - x0) // 3] = _texture(720)[y0:y1, x0:x0 + (x1 - x0) // 3]
    h = state.h.copy()
    assert not tracker._snap_dense(prepared, state, tracker._warp_reference(prepared, state.h, hidden))
    np.testing.assert_array_equal(state.h, h)


def test_anchor_frame_is_aligned_without_keypoints_while_tracking_holds(monkeypatch):
    """At an anchor frame a reference followed by its tracked points is aligned to itself
    from the tracked homography (1.5, 1 px off here), its corners and then densely;
    keypoints are not needed."""
    tracker, prepared = _texture_tracker()
    gray = _render(_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    monkeypatch.setattr(tracker, "_anchor", lambda *a: pytest.fail("registered by keypoints"))
    polished: list[int] = []
    polish = tracker._polish
    monkeypatch.setattr(tracker, "_polish", lambda *a: polished.append(1) or polish(*a))
    truth = np.linalg.inv(FOLLOWED_FRAME_FROM_REF)
    state = _State(h=truth @ np.array([[1, 0, 1.5], [0, 1, -1.0], [0, 0, 1.0]]),
                   since_anchor=TrackerConfig().anchor_interval - 1)
    tracker._seed(prepared, state, gray)
    state.origin, state.origin_gray = state.raw.copy(), gray
    status, count = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    assert status == REGISTERED and count >= TrackerConfig().min_tracked
    assert polished == [1]  # aligned densely too, as a registration is
    q = np.array([[256.0, 256.0], [100.0, 400.0]])
    assert np.linalg.norm(apply(state.h, apply(FOLLOWED_FRAME_FROM_REF, q)) - q, axis=1).max() < 0.05
    assert state.since_anchor == 0 and state.origin_gray is gray


@pytest.mark.parametrize(("snap", "dense", "dense_works", "calls"), [
    (True, True, True, ["dense"]), (True, True, False, ["dense", "corners"]),
    (True, False, True, ["corners"]), (False, True, True, [])])
def test_tracked_frames_are_snapped_unless_turned_off(monkeypatch, snap, dense, dense_works, calls):
    """A tracked frame is aligned densely, or by its corners where that fails or is off."""
    config = TrackerConfig(snap=snap, snap_dense=dense)
    camera = CameraModel.ideal(1280, 720)
    prepared = prepare_reference(Reference("tex", _texture(512)), config)
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared], config)
    gray = _render(_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    snapped: list[str] = []
    monkeypatch.setattr(tracker, "_snap", lambda *a: snapped.append("corners"))
    monkeypatch.setattr(tracker, "_snap_dense", lambda *a: snapped.append("dense") or dense_works)
    state = _State(h=np.linalg.inv(FOLLOWED_FRAME_FROM_REF))
    tracker._seed(prepared, state, gray)
    state.origin, state.origin_gray = state.raw.copy(), gray
    status, _ = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    assert status == TRACKED and snapped == calls


@pytest.mark.parametrize("points, min_kept, status", [(16, 12, TRACKED), (16, 24, LOST), (8, 12, LOST)])
def test_half_hidden_reference_is_kept_on_its_tracked_points(monkeypatch, points, min_kept, status):
    """Too few tracked points are left to count as strong (``min_tracked`` 24: a person
    hides most of the picture), and the re-registration and the alignment both fail.
    With at least ``min_kept`` of them the reference stays located, at its true pose.
    (Following it by its blocks in view, which would find it in this frame, is off here.)"""
    tracker, prepared = _texture_tracker()
    tracker.cfg = TrackerConfig(min_kept=min_kept, coast=False)
    frame_from_ref = FOLLOWED_FRAME_FROM_REF
    gray = _render(_texture(512), frame_from_ref, (1280, 720))
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    monkeypatch.setattr(tracker, "_anchor", lambda *a: Estimate(None, 0, 0, "too few matches"))
    monkeypatch.setattr(tracker, "_align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(tracker, "_search", lambda *a: Estimate(None, 0, 0, "too few matches"))
    g = np.linspace(60, 450, 4)
    ref_pts = np.array([[x, y] for x in g for y in g])[:points]
    raw = apply(frame_from_ref, ref_pts).astype(np.float32).reshape(-1, 1, 2)
    state = _State(h=np.linalg.inv(frame_from_ref), raw=raw, ref=ref_pts,
                   velocity=np.zeros_like(raw), since_anchor=3)
    found, count = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    assert found == status
    if status == TRACKED:
        assert count == points
        q = np.array([[256.0, 256.0]])
        assert np.linalg.norm(apply(state.h, apply(frame_from_ref, q)) - q) < 0.05
    else:
        assert state.h is None


def _blobs(w: int = 384, h: int = 300, seed: int = 2) -> np.ndarray:
    """A picture of alike bright discs in rows on a dark ground (the coins): its keypoints
    look alike, so the ratio test rejects most of their matches."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 40, np.uint8)
    for y in np.linspace(45, h - 45, 4):
        for x in np.linspace(40, w - 40, 6):
            r = int(rng.integers(17, 23))
            cv2.circle(img, (int(x), int(y)), r, int(rng.integers(170, 230)), -1, cv2.LINE_AA)
            cv2.circle(img, (int(x), int(y)), r // 2, int(rng.integers(120, 160)), 2, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def _smeared_view(picture: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """A 1280x720 frame of a pale, mottled wall with ``picture`` (384x300) 192 px wide on
    it (or nothing), smeared by 18 px of horizontal motion, and ``frame_from_ref``."""
    frame_from_ref = np.array([[0.5, 0.004, 760.0], [-0.003, 0.5, 230.0], [0.0, 0.0, 1.0]])
    wall = cv2.resize(np.random.default_rng(5).uniform(120, 180, (9, 16)).astype(np.float32),
                      (1280, 720), interpolation=cv2.INTER_CUBIC).astype(np.uint8)
    gray = wall
    if picture is not None:
        big = _render(picture, frame_from_ref, (1280, 720))
        white = np.full(picture.shape, 255, np.uint8)
        inside = _render(white, frame_from_ref, (1280, 720)).astype(np.float32) / 255
        gray = (big * inside + wall * (1 - inside)).astype(np.uint8)
    return cv2.filter2D(gray, -1, np.full((1, 18), 1 / 18, np.float32)), frame_from_ref


def _picture_tracker(picture, config: TrackerConfig = TrackerConfig(), shown: bool = True) -> tuple[
        AnchorTracker, PreparedReference, np.ndarray, np.ndarray]:
    """A tracker of ``picture()`` with ``config``, and ``_smeared_view`` of it (of the bare
    wall where not ``shown``): tracker, prepared picture, frame and ``frame_from_ref``."""
    camera = CameraModel.ideal(1280, 720)
    prepared = prepare_reference(Reference("picture", picture()), config)
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared], config)
    gray, frame_from_ref = _smeared_view(picture() if shown else None)
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    return tracker, prepared, gray, frame_from_ref


def _blob_tracker(picture: bool, step: float) -> tuple[AnchorTracker, PreparedReference, np.ndarray,
                                                       np.ndarray, np.ndarray]:
    """A tracker of the blobs in ``_smeared_view(picture)``, the view having moved ``step``
    px (horizontally) since the last frame: tracker, prepared blobs, frame,
    ``frame_from_ref`` and a gaze point on the picture (or where it would be)."""
    tracker, prepared, gray, frame_from_ref = _picture_tracker(_blobs, shown=picture)
    tracker.gate.step = np.array([step, 0.0])
    gaze = apply(frame_from_ref, np.array([[250.0, 120.0]]))[0]
    return tracker, prepared, gray, frame_from_ref, gaze


@pytest.mark.parametrize("picture", [True, False])
def test_a_smeared_picture_of_alike_blobs_is_found_as_a_whole(picture):
    """Where SIFT around the gaze finds too few consistent matches (alike blobs, smeared by
    a turn), the reference is looked for as a whole picture: found at its true pose where
    it is, and not found on the bare wall."""
    tracker, prepared, gray, frame_from_ref, gaze = _blob_tracker(picture, -27.0)
    state = _State()
    by_keypoints = tracker._register(prepared, state, gray, _Searches(tracker, gray, gaze).window())
    assert not by_keypoints and state.h is None
    found = tracker._find_whole(prepared, state, gray, gaze)
    assert bool(found) == picture and (state.h is not None) == picture
    if picture:
        corners = np.array([[0.0, 0.0], [384.0, 0.0], [384.0, 300.0], [0.0, 300.0], [192.0, 150.0]])
        err = np.linalg.norm(apply(state.h, apply(frame_from_ref, corners)) - corners, axis=1)
        assert err.max() < 0.01 * 384


@pytest.mark.parametrize("step, searched", [(-27.0, True), (-6.0, False)])
def test_the_whole_picture_search_is_made_only_in_a_smeared_view(monkeypatch, step, searched):
    """In a sharp view SIFT finds what can be found; the costlier whole-picture search is
    made where the view moves by ``whole_min_motion`` or more per frame."""
    tracker, prepared, gray, _, gaze = _blob_tracker(True, step)
    calls = []
    monkeypatch.setattr(tracker, "_find_whole", lambda *a: calls.append(a) or Estimate(None, 0, 0, "x"))
    tracker._search(prepared, _State(), gray, _Searches(tracker, gray, gaze))
    assert len(calls) == int(searched)


def _soft(w: int = 384, h: int = 300) -> np.ndarray:
    """A soft picture: one broad bright glow on a dark ground, nothing sharp in it."""
    y, x = np.mgrid[0:h, 0:w]
    return (60 + 120 * np.exp(-((x - w / 2) ** 2 + (y - h / 2) ** 2) / (2 * 110.0**2))).astype(np.uint8)


@pytest.mark.parametrize("picture, max_shifted, kept", [
    (_blobs, 0.8, True), (_soft, 0.8, False), (_soft, 1.0, True)])
def test_a_whole_picture_alignment_is_kept_only_where_it_is_pinned_down(picture, max_shifted, kept):
    """Started from the true pose, both pictures align to the smeared frame (correlation
    ~0.999); the soft one correlates almost as well shifted by a tenth of its size (0.93 of
    that), so it is not kept, unless ``whole_max_shifted`` lets any such alignment stand."""
    config = TrackerConfig(whole_max_shifted=max_shifted)
    tracker, prepared, gray, frame_from_ref = _picture_tracker(picture, config)
    state = _State()
    smear = np.array([-18.0, 0.0])
    assert tracker._whole_aligned(prepared, state, gray, np.linalg.inv(frame_from_ref), smear) == kept
    peak, _ = tracker._distinctness(prepared, state.h, gray, smear)
    assert peak > 0.99


def test_a_whole_picture_pass_that_loses_the_picture_is_not_kept(monkeypatch):
    """Each pass of the whole-picture alignment starts from the last; one that leaves the
    picture where it no longer correlates by ``blur_min_correlation`` (here 40 frame px
    off, as a soft picture may run) is dropped, and the alignment before it stands."""
    tracker, prepared, gray, frame_from_ref = _picture_tracker(_soft, TrackerConfig(whole_max_shifted=1.0))
    true_h = np.linalg.inv(frame_from_ref)
    off_h = true_h @ np.array([[1.0, 0.0, -40.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    poses = iter([true_h, off_h, off_h])

    def aligned(ref, s, gray, levels=2, blur=None, **kw):
        s.h = next(poses)
        return True

    monkeypatch.setattr(tracker, "_refine", aligned)
    state = _State()
    assert tracker._whole_aligned(prepared, state, gray, off_h, np.array([-18.0, 0.0]))
    np.testing.assert_allclose(state.h, true_h)
    assert next(poses, None) is None  # both passes were made


@pytest.mark.parametrize("step, coast, outcome", [(-27.0, True, "realigned"), (-6.0, False, "carried"),
                                                 (-6.0, True, "blocks")])
def test_a_picture_tracked_into_a_fast_turn_is_aligned_in_the_smeared_frame(monkeypatch, step, coast,
                                                                             outcome):
    """In a fast turn the tracked points run low (14, under ``min_tracked``) and their
    homography drifts (here 3 px off in the frame); keypoints fail on the smear.  Where the
    view moves by ``whole_min_motion`` or more per frame, the reference is aligned in the
    smeared frame from the tracked homography: back at its true pose, with fresh points.
    In a slower view its blocks put it back (:meth:`AnchorTracker._coast`); without them
    the tracked points carry on as they are."""
    tracker, prepared, gray, frame_from_ref, _ = _blob_tracker(True, step)
    tracker.cfg = TrackerConfig(coast=coast)
    monkeypatch.setattr(tracker, "_anchor", lambda *a: Estimate(None, 0, 0, "too few matches"))
    monkeypatch.setattr(tracker, "_align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(tracker, "_track", lambda *a: 14)
    off = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]]) @ frame_from_ref
    ref_pts = np.array([[x, y] for x in np.linspace(60, 320, 7) for y in (80.0, 220.0)])
    raw = apply(off, ref_pts).astype(np.float32).reshape(-1, 1, 2)
    state = _State(h=np.linalg.inv(off), raw=raw, ref=ref_pts, velocity=np.zeros_like(raw),
                   since_anchor=3)
    status, count = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    assert status == TRACKED
    corners = np.array([[0.0, 0.0], [384.0, 0.0], [384.0, 300.0], [0.0, 300.0]])
    err = np.linalg.norm(apply(state.h, apply(frame_from_ref, corners)) - corners, axis=1).max()
    if outcome == "realigned":
        assert count >= tracker.cfg.min_tracked and err < 0.005 * 384
    elif outcome == "blocks":
        assert count == len(state.raw) >= tracker.cfg.coast_min_blocks and err < 0.005 * 384
    else:
        assert count == 14 and err > 0.015 * 384


@pytest.mark.parametrize("points, filled", [(16, 3), (8, 0)])
def test_backfill_follows_a_half_hidden_picture_on_its_tracked_points(monkeypatch, points, filled):
    """Following a newly found reference back, tracking keeps too few points to count as
    strong (a person in front) and the alignment fails: with at least ``min_kept`` points
    the earlier frames are still located on them, as forward tracking keeps them."""
    tracker, prepared = _texture_tracker()
    tracker.gaze_history = deque([None] * 4, maxlen=31)
    monkeypatch.setattr(tracker, "_track", lambda *a: points)
    monkeypatch.setattr(tracker, "_realign", lambda *a: False)
    h = np.linalg.inv(FOLLOWED_FRAME_FROM_REF)
    state = _State(h=h, raw=np.zeros((points, 1, 2), np.float32), ref=np.zeros((points, 2)))
    frames = deque([np.zeros((720, 1280), np.uint8)] * 4, maxlen=31)
    hs = np.full((4, 3, 3), np.nan)
    st = np.array([LOST, LOST, LOST, REGISTERED], np.int8)
    inl = np.zeros(4, np.int32)
    done = tracker._backfill(prepared, state, 3, frames, hs, st, inl)
    assert done == [2, 1, 0][:filled]
    assert (st[:3] == TRACKED).sum() == filled == np.isfinite(hs[:3]).all(axis=(1, 2)).sum()


def _half_hidden(frame_from_ref: np.ndarray, hidden: float, smear: float = 0.0) -> np.ndarray:
    """``_texture(512)`` seen through ``frame_from_ref`` with the left ``hidden`` share of it
    covered by a smooth shade (someone in front), smeared by ``smear`` px of horizontal
    motion."""
    gray = _render(_texture(512), frame_from_ref, (1280, 720))
    left = apply(frame_from_ref, np.array([[0.0, 256.0], [512.0, 256.0]]))[:, 0]
    edge = int(round(left[0] + hidden * (left[1] - left[0])))
    gray[:, :edge] = np.tile(np.linspace(60, 100, edge), (720, 1)).astype(np.uint8)
    if smear >= 2:
        n = int(round(smear))
        gray = cv2.filter2D(gray, -1, np.full((1, n), 1 / n, np.float32))
    return gray


@pytest.mark.parametrize("hidden, coast, status", [(0.6, True, TRACKED), (0.6, False, LOST),
                                                   (1.0, True, LOST)])
def test_a_half_hidden_picture_is_followed_through_a_turn_by_its_blocks_in_view(
        monkeypatch, hidden, coast, status):
    """The view turns 22 px in a frame and someone hides 60 % of the picture: no tracked
    point is left and every alignment of the whole picture fails.  The blocks left in view,
    looked for where the view's motion puts them, keep it located at its true pose; with
    ``coast`` off it is lost, and wholly hidden it is lost too."""
    tracker, prepared = _texture_tracker()
    tracker.cfg = TrackerConfig(coast=coast)
    before = FOLLOWED_FRAME_FROM_REF
    now = np.array([[1.0, 0.0, -22.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ before
    gray = _half_hidden(now, hidden, smear=11.0)
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    tracker.gate.step = np.array([-22.0, 0.0])
    for failing in ("_anchor", "_search"):
        monkeypatch.setattr(tracker, failing, lambda *a: Estimate(None, 0, 0, "too few matches"))
    monkeypatch.setattr(tracker, "_align_in_place", lambda *a, **kw: False)
    monkeypatch.setattr(tracker, "_aligned_smeared", lambda *a: False)
    state = _State(h=np.linalg.inv(before), since_anchor=3)
    found, count = tracker._step(prepared, state, gray, gray, _Searches(tracker, gray, None))
    assert found == status
    if status == TRACKED:
        assert count == len(state.raw) >= TrackerConfig().coast_min_blocks
        q = np.array([[400.0, 100.0], [400.0, 400.0], [256.0, 256.0]])  # in view, and hidden
        assert np.linalg.norm(apply(state.h, apply(now, q)) - q, axis=1).max() < 0.5  # ref px
        assert state.origin_gray is gray  # its points are followed from this frame on


@pytest.mark.parametrize("coast, filled", [(True, [3, 2, 1, 0]), (False, [3])])
def test_backfill_follows_a_half_hidden_picture_back_by_its_blocks_in_view(monkeypatch, coast, filled):
    """A reference found in frame 4 is followed back: tracking holds into frame 3 and then
    fails (60 % of the picture hidden), and so does every alignment.  The blocks in view,
    looked for where the view's motion (6 px a frame) puts them, fill frames 2, 1 and 0
    at their true poses; with ``coast`` off backfill stops at frame 3."""
    tracker, prepared = _texture_tracker()
    tracker.cfg = TrackerConfig(coast=coast)
    tracker.gaze_history = deque([None] * 5, maxlen=31)
    tracker.view_motion = deque([np.array([6.0, 0.0])] * 5, maxlen=31)
    poses = [np.array([[1.0, 0.0, 6.0 * j], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ FOLLOWED_FRAME_FROM_REF
             for j in range(5)]
    frames = deque([_half_hidden(pose, 0.6) for pose in poses], maxlen=31)
    calls = []

    def track(state, *a):  # into frame 3 at its true pose, then nothing holds
        calls.append(a)
        if len(calls) == 1:
            state.h = np.linalg.inv(poses[3])
            return TrackerConfig().min_tracked
        return 0

    monkeypatch.setattr(tracker, "_track", track)
    monkeypatch.setattr(tracker, "_realign", lambda *a: False)
    raw = np.zeros((30, 1, 2), np.float32)
    state = _State(h=np.linalg.inv(poses[4]), raw=raw, ref=np.zeros((30, 2)))
    hs = np.full((5, 3, 3), np.nan)
    st = np.array([LOST, LOST, LOST, LOST, REGISTERED], np.int8)
    done = tracker._backfill(prepared, state, 4, frames, hs, st, np.zeros(5, np.int32))
    assert done == filled
    q = np.array([[400.0, 100.0], [256.0, 256.0]])
    for j in filled:
        assert np.linalg.norm(apply(hs[j], apply(poses[j], q)) - q, axis=1).max() < 0.5


@pytest.mark.parametrize("moved, found", [(0.05, True), (0.15, False)])
def test_a_reference_lost_under_someone_in_front_is_looked_for_where_it_was(monkeypatch, moved, found):
    """A reference lost while followed (someone stepped in front of it) is searched for with
    SIFT in the region where it was, where the whole-frame search misses it (a small
    picture among many): found there at its true pose once it is in view again, until the
    view has moved ``lost_motion`` of its width or more since."""
    tracker, prepared = _texture_tracker()
    gray = _render(_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    tracker.gate = MotionGate(1280, 720)
    tracker.gate.update(gray)
    tracker.gate.total = moved * 1280
    search = _Searches(tracker, gray, None)
    monkeypatch.setattr(search, "orb", lambda: (np.zeros((0, 2)), np.zeros((0, 256), np.float32)))
    was = np.linalg.inv(FOLLOWED_FRAME_FROM_REF) @ np.array([[1, 0, 6.0], [0, 1, -4.0], [0, 0, 1]])
    state = _State(lost_h=was, motion_at_loss=0.0)
    est = tracker._search(prepared, state, gray, search)
    assert bool(est) == found and (state.h is not None) == found
    assert state.lost_h is None  # found there, or the view has moved on from it
    if found:
        q = np.array([[100.0, 100.0], [400.0, 300.0]])
        assert np.linalg.norm(apply(state.h, apply(FOLLOWED_FRAME_FROM_REF, q)) - q, axis=1).max() < 0.3


def _settle_scene(start: int, step: float = 40.0) -> tuple[
        AnchorTracker, PreparedReference, _State, deque, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Frames 0..5 of the texture moving ``step`` px a frame, registered at ``start`` and at
    5 at their true poses; the frames between tracked by homographies whose points slid
    2 px more on the picture with each frame."""
    tracker, prepared = _texture_tracker()
    poses = [np.array([[1.0, 0.0, step * j], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ FOLLOWED_FRAME_FROM_REF
             for j in range(6)]
    tracker.view_motion = deque([np.array([step, 0.0])] * 6, maxlen=31)
    history = deque([_render(_texture(512), pose, (1280, 720)) for pose in poses], maxlen=31)
    slid = [np.array([[1.0, 0.0, 2.0 * (j - start)], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) for j in range(6)]
    hs = np.array([s @ np.linalg.inv(pose) for s, pose in zip(slid, poses, strict=True)])
    st = np.array([LOST] * start + [REGISTERED] + [TRACKED] * (4 - start) + [REGISTERED], np.int8)
    state = _State(h=np.linalg.inv(poses[5]))
    tracker._seed_confirmed(prepared, state, history[-1])
    return tracker, prepared, state, history, hs, st, poses


@pytest.mark.parametrize("start", [0, 2])
def test_frames_tracked_between_registrations_are_settled_back(start):
    """Where the registration of frame 5 finds the reference off where tracking had it (its
    points lost in a fast turn, so no tracked estimate to compare), it is followed back from
    there and each frame tracked since the previous registration is put between the two
    estimates, the nearer registration weighing more (weights growing with the square of
    the distance): the slid frames come within 0.3 px of that blend, nearer the truth."""
    tracker, prepared, state, history, hs, st, poses = _settle_scene(start)
    before = hs.copy()
    moved = tracker._settle_back(prepared, state, 5, history, hs, st)
    assert moved == list(range(4, start, -1))
    q = np.array([[256.0, 256.0]])
    for j in range(start + 1, 5):
        err = np.linalg.norm(apply(hs[j], apply(poses[j], q)) - q)
        w = (j - start) ** 2 / ((j - start) ** 2 + (5 - j) ** 2)
        assert abs(err - (1 - w) * 2.0 * (j - start)) < 0.3
        assert np.linalg.norm(apply(before[j], apply(poses[j], q)) - q) == pytest.approx(2.0 * (j - start))
    assert np.array_equal(hs[[start, 5]], before[[start, 5]])


@pytest.mark.parametrize("case", ["agreed", "no registration before", "slow view"])
def test_frames_are_not_settled_back_where_tracking_agreed_or_nothing_anchors_them(case):
    """Tracking put frame 5 where its registration did (within ``settle_min_px``), the
    frames before were found without a registration to start from, or the view moved less
    than ``settle_min_motion`` a frame (no smear for points to slide in): nothing is moved."""
    tracker, prepared, state, history, hs, st, _ = _settle_scene(0, 30.0 if case == "slow view" else 40.0)
    if case == "agreed":
        state.predicted = state.h @ np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    else:
        st[0] = LOST
    before = hs.copy()
    assert tracker._settle_back(prepared, state, 5, history, hs, st) == []
    assert np.array_equal(hs, before)


def test_frames_before_where_following_back_failed_are_slid_by_their_share(monkeypatch):
    """Following back from frame 5 holds into frames 4 and 3 and then fails: frames 4 and 3
    are blended as before, and frames 1 and 2 are slid on the reference by 1/3 and 2/3 of
    the correction frame 3 got (there 6 * 9/13 px of its 6), within 0.3 px."""
    tracker, prepared, state, history, hs, st, poses = _settle_scene(0)
    track, calls = tracker._track, []

    def failing_third(*a):
        calls.append(a)
        return 0 if len(calls) == 3 else track(*a)

    monkeypatch.setattr(tracker, "_track", failing_third)
    assert tracker._settle_back(prepared, state, 5, history, hs, st) == [4, 3, 1, 2]
    q = np.array([[256.0, 256.0]])
    fixed_at_3 = 6.0 * 9 / 13
    for j in (1, 2):
        err = np.linalg.norm(apply(hs[j], apply(poses[j], q)) - q)
        assert abs(err - (2.0 * j - j / 3 * fixed_at_3)) < 0.3


def test_each_frame_is_handed_on_with_the_views_motion_into_it(monkeypatch):
    """The frame hook gets the view's motion into each frame (for the occlusion check's
    look through motion blur): a textured view whose content moves 12 px right and 4 px up
    a frame, measured to within 1 px; the first frame of a chunk, with nothing before it,
    none.  Frames filled in backwards (a reference found in frame 3 and followed back to
    frame 0) are handed on again with their own motion, not the newest frame's."""
    texture = _texture(900)
    camera = CameraModel.ideal(640, 480)
    frames = [(i, np.ascontiguousarray(texture[100 + 4 * i: 580 + 4 * i, 200 - 12 * i: 840 - 12 * i]))
              for i in range(6)]
    prepared = prepare_reference(Reference("tex", texture[:256, :256].copy()), TrackerConfig())
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(), [prepared])
    at = iter(range(6))

    def step(ref, s, gray, prev, search):
        if next(at) < 3:
            return LOST, 0
        s.h = np.eye(3)
        return REGISTERED, 50

    monkeypatch.setattr(tracker, "_step", step)
    monkeypatch.setattr(tracker, "_backfill", lambda *a: [2, 1, 0])
    seen: list[tuple[int, np.ndarray]] = []
    tracker.run_chunk(frames, 0, 6, on_frame=lambda index, gray, hs, motion: seen.append((index, motion)))
    assert [i for i, _ in seen] == [0, 1, 2, 2, 1, 0, 3, 4, 5]
    for index, motion in seen:
        assert motion == pytest.approx([0.0, 0.0] if index == 0 else [12.0, -4.0], abs=1.0)


def test_whole_frame_search_works_at_a_1280_px_view_whatever_the_video(monkeypatch):
    """A 2560x1440 frame's ORB search runs on the frame reduced to 1280x720 (bounded work a
    frame), its keypoints reported in the frame's own pixels."""
    from gazemap.tracking import anchor

    shapes: list[tuple[int, ...]] = []
    orb = anchor.detect_orb

    def spied(gray, *args):
        shapes.append(gray.shape)
        return orb(gray, *args)

    monkeypatch.setattr(anchor, "detect_orb", spied)
    camera = CameraModel.ideal(2560, 1440)
    prepared = prepare_reference(Reference("tex", _texture(512)), TrackerConfig())
    tracker = AnchorTracker(camera, camera.undistorted_camera_matrix(1.0), [prepared])
    frame = np.full((1440, 2560), 90, np.uint8)
    frame[400:912, 1000:1512] = _texture(512)
    shapes.clear()  # the reference's own, prepared above
    pts, _ = anchor._Searches(tracker, frame, None).orb()
    assert shapes == [(720, 1280)] and len(pts) > 50
    assert (pts >= [996, 396]).all() and (pts <= [1515, 915]).all()
