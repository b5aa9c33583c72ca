"""The occlusion check: the frame around the gaze point compared with the reference."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.lattice import RawLattice
from gazemap.mapping.levels import level_fit
from gazemap.mapping.occlusion import (
    OcclusionConfig,
    ReferencePyramid,
    edge_sides,
    firm_samples,
    patch_scores,
)


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A textured reference, and the frame showing it moved by (300, 150) px."""
    noise = np.random.default_rng(3).uniform(0, 255, (400, 600)).astype(np.float32)
    ref = np.clip(cv2.GaussianBlur(noise, (0, 0), 3.0) * 4 - 384, 0, 255).astype(np.uint8)
    return ref, *_seen(ref)


@pytest.mark.parametrize("inner_share, inner_shift_px, score", [(0.0, 0.0, 0.520), (0.5, 0.0, 0.199),
                                                              (0.5, 3.2, 0.290)])
def test_small_thing_in_front_of_the_gaze_point_is_caught_by_the_inner_patch(inner_share, inner_shift_px,
                                                                              score):
    """A flat disk of 10 px radius covers the gaze point; the compared patch is 32 px
    (2.5 % of 1280) to either side.  The whole patch still mostly shows the picture
    (correlation 0.52, above the 0.35 threshold); its inner half does not (0.20), nor with
    its frame patch 3.2 px off the reference's in any direction (0.29 at best).  A gaze
    point away from the disk matches exactly in every case."""
    ref, gray, ref_from_frame = _scene()
    cv2.circle(gray, (600, 350), 10, 200, -1)
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(inner_share=inner_share, inner_shift_px=inner_shift_px)
    gaze = np.array([[600.0, 350.0], [500.0, 300.0]])
    s = patch_scores(gray, ReferencePyramid(ref), ref_from_frame, RawLattice(camera,
                     camera.undistorted_camera_matrix()), gaze, config)
    assert (s[0] < config.threshold) == (inner_share > 0)
    assert s[0] == pytest.approx(score, abs=0.01)
    assert s[1] == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("gap, inner_trusted, least_share, score", [
    (28, 2.0, 0.0, 0.306), (28, 0.8, 0.0, 0.827), (20, 0.8, 0.0, 0.269), (20, 0.8, 0.25, 1.0),
    (12, 0.8, 0.25, 0.130)])
def test_picture_seen_through_a_gap_in_something_in_front_is_seen(gap, inner_trusted, least_share, score):
    """Something flat in front covers 100 x 100 px around the gaze point but for a square
    gap around it (the picture between a person's head and shoulder).  With a gap of 28
    px the whole patch correlates by 0.31, below the 0.35 threshold, and no straight
    outline splits it; the inner patch correlates by 0.83, enough to count alone: seen
    (taking the lower of the two, ``inner_trusted`` above 1, calls it hidden).  With a gap
    of 20 px the inner patch holds some of the thing in front too (0.27); the least patch
    (8 px to each side) shows only the picture (1.0).  A gap of 12 px is too narrow for
    any of them: hidden."""
    ref, gray, ref_from_frame = _scene()
    h = gap // 2
    seen = gray[350 - h:350 + h, 600 - h:600 + h].copy()
    gray[300:400, 550:650] = 170
    gray[350 - h:350 + h, 600 - h:600 + h] = seen
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(inner_trusted=inner_trusted, least_share=least_share)
    s = patch_scores(gray, ReferencePyramid(ref), ref_from_frame, RawLattice(camera,
                     camera.undistorted_camera_matrix()), np.array([[600.0, 350.0]]), config)
    assert s[0] == pytest.approx(score, abs=0.01)


@pytest.mark.parametrize("inner_share, inner_shift_px, hidden", [(0.0, 0.0, 0), (0.5, 0.0, 15),
                                                               (0.5, 3.2, 0)])
def test_slightly_misregistered_picture_is_not_taken_for_something_in_front(inner_share, inner_shift_px,
                                                                            hidden):
    """The reference's position is 4 px off at 200 gaze points on the picture.  The whole
    patch still matches everywhere; the inner patch alone would call 15 of them hidden;
    with its frame patch also tried 3.2 px off the reference's in each direction, none."""
    ref, gray, ref_from_frame = _scene()
    off = ref_from_frame @ np.array([[1, 0, 4.0], [0, 1, 0], [0, 0, 1]])
    rng = np.random.default_rng(1)
    gaze = np.column_stack([rng.uniform(350, 850, 200), rng.uniform(200, 500, 200)])
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(inner_share=inner_share, inner_shift_px=inner_shift_px)
    s = patch_scores(gray, ReferencePyramid(ref), off, RawLattice(camera, camera.undistorted_camera_matrix()),
                     gaze, config)
    assert int(np.sum(s < config.threshold)) == hidden


def test_gaze_beside_the_outline_of_something_in_front_is_put_on_its_side():
    """A smooth grey occluder (a person's coat) covers the picture right of x = 602.  Gaze
    points 2 to 6 px inside it lie in patches that mostly show the picture, and correlate
    with it by 0.58-0.69, above the 0.35 threshold: without the split (and the inner patch
    taken alone where it matches), all three count as visible.  Split along the outline,
    they are put on the occluder's side (0); the one 2 px outside, whose patch straddles
    the outline too, is seen by its inner patch (0.86), and points further away keep
    their correlation."""
    ref, gray, ref_from_frame = _scene()
    rows = np.arange(720, dtype=np.float64)[:, None] * np.ones((1, 1280))
    gray[:, 602:] = (120 + 0.2 * (rows[:, 602:] - 350)).astype(np.uint8)
    camera = CameraModel.ideal(1280, 720)
    gaze = np.array([[596.0, 350.0], [600.0, 350.0], [604.0, 350.0], [606.0, 350.0], [608.0, 350.0],
                     [500.0, 300.0]])
    lattice = RawLattice(camera, camera.undistorted_camera_matrix())
    args = (gray, ReferencePyramid(ref), ref_from_frame, lattice, gaze)
    whole = patch_scores(*args, OcclusionConfig(edge_below=-1.0, inner_trusted=2.0))
    split = patch_scores(*args, OcclusionConfig())
    assert whole[:5] == pytest.approx([0.861, 0.781, 0.685, 0.648, 0.584], abs=0.01)
    assert split[2:5].tolist() == [0.0, 0.0, 0.0]
    assert split[:2] == pytest.approx([0.951, 0.859], abs=0.01) and split[5] == pytest.approx(1.0, abs=1e-4)


def test_edge_sides_needs_the_picture_to_follow_the_reference_on_its_side():
    """Half of a patch is a copy of the reference, the other half flat: the centre is put on
    whichever half it lies in.  With the copy inverted (negatively correlated) no split
    holds, nor in a patch that matches the reference everywhere."""
    g = OcclusionConfig().edge_grid
    rng = np.random.default_rng(5)
    ref = cv2.GaussianBlur(rng.uniform(0, 255, (g, g)).astype(np.float32), (0, 0), 1.5) * 3 - 255
    cols = np.arange(g)[None, :] * np.ones((g, 1))
    frames = []
    for edge, sign in ((g // 2 - 2, 1), (g // 2 + 3, 1), (g // 2 + 3, -1)):  # flat from column ``edge`` on
        f = np.where(cols < edge, 128 + sign * (ref - ref.mean()), 100.0)
        frames.append(f)
    frames.append(ref.copy())
    out = edge_sides(np.array([f.ravel() for f in frames]), np.array([ref.ravel()] * 4))
    assert out[0] == 0.0 and out[1] == 1.0
    assert np.isnan(out[2]) and np.isnan(out[3])



def _blurred(gray: np.ndarray, taps: int) -> np.ndarray:
    """``gray`` smeared along x by a motion of ``taps`` - 1 px during the exposure."""
    kernel = np.full((1, taps), 1.0 / taps, np.float32)
    return np.clip(cv2.filter2D(gray.astype(np.float32), -1, kernel, borderType=cv2.BORDER_REPLICATE)
                   + 0.5, 0, 255).astype(np.uint8)


def _seen(ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frame showing ``ref`` moved by (300, 150) px, and ``ref_from_frame``."""
    frame_from_ref = np.array([[1.0, 0, 300], [0, 1.0, 150], [0, 0, 1]])
    gray = cv2.warpPerspective(ref, frame_from_ref, (1280, 720), borderValue=(90,))
    return gray, np.linalg.inv(frame_from_ref)


def test_picture_seen_through_motion_blur_is_scored_against_the_smeared_reference():
    """The view moved 72 px between frames and the exposure took a third of that: the
    frame is smeared by 24 px along x.  Its fine texture no longer correlates with the
    sharp reference (0.32, below the threshold), but it does with the reference smeared
    alike (0.998-0.999).  Without the view's motion, or with it along the other axis,
    nothing changes."""
    noise = np.random.default_rng(3).uniform(0, 255, (400, 600)).astype(np.float32)
    fine = cv2.GaussianBlur(noise, (0, 0), 1.0)
    ref = np.clip(128 + (fine - fine.mean()) / fine.std() * 40, 0, 255).astype(np.uint8)
    gray, ref_from_frame = _seen(ref)
    camera = CameraModel.ideal(1280, 720)
    gaze = np.array([[450.0, 250.0], [600.0, 350.0], [750.0, 400.0]])
    args = (_blurred(gray, 25), ReferencePyramid(ref), ref_from_frame, RawLattice(camera,
            camera.undistorted_camera_matrix()), gaze)
    config = OcclusionConfig()
    sharp = patch_scores(*args, config)
    assert sharp == pytest.approx([0.318, 0.316, 0.323], abs=0.01)
    assert patch_scores(*args, config, motion=np.array([72.0, 0.0])) == pytest.approx([0.999, 0.999, 0.998],
                                                                                      abs=0.005)
    assert patch_scores(*args, config, motion=np.array([0.0, 72.0])).tolist() == sharp.tolist()
    assert patch_scores(*args, OcclusionConfig(), motion=np.array([72.0, 0.0]), blur_shares=()).tolist() == \
        sharp.tolist()


def test_something_smooth_in_front_stays_hidden_through_motion_blur():
    """A smooth grey occluder (a coat) in front of a picture of vertical stripes 12 px
    apart, in a frame smeared by 24 px along x.  Smeared alike, the stripes average out to
    a flat reference patch, which tells nothing: it does not count as 'nothing in front'
    (the sharp check's rule for flat reference patches), and the gaze points stay hidden."""
    x = np.arange(600)[None, :] * np.ones((400, 1))
    ref = (128 + 60 * np.sin(2 * np.pi * x / 12)).astype(np.uint8)
    gray, ref_from_frame = _seen(ref)
    coat = 120 + np.random.default_rng(4).normal(0, 2, (720, 200))
    gray[:, 560:760] = np.clip(coat, 0, 255).astype(np.uint8)
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig()
    s = patch_scores(_blurred(gray, 25), ReferencePyramid(ref), ref_from_frame, RawLattice(camera,
                     camera.undistorted_camera_matrix()), np.array([[640.0, 300.0], [660.0, 400.0]]), config,
                     motion=np.array([72.0, 0.0]))
    assert (s < config.threshold).all()


def test_reference_pyramid_samples_where_asked():
    ramp = np.tile(np.arange(256, dtype=np.float32), (64, 1)).astype(np.uint8)
    pyramid = ReferencePyramid(ramp)
    xy = np.array([[40.0, 30.0], [101.0, 20.0], [180.5, 33.0]])
    for scale in (1.0, 2.0, 4.0, 8.0):
        np.testing.assert_allclose(pyramid.sample(xy, scale), xy[:, 0], atol=0.05)


def _flat_patch_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A textured reference with a flat dark patch (grey 20, 120 px square at reference
    (240..360, 140..260)), seen at gain 0.8 and offset 20 (the frame's exposure), moved by
    (300, 150) px."""
    ref, _, _ = _scene()
    ref = ref.copy()
    ref[140:260, 240:360] = 20
    seen = np.clip(ref.astype(np.float32) * 0.8 + 20, 0, 255).astype(np.uint8)
    gray, ref_from_frame = _seen(seen)
    return ref, gray, ref_from_frame


def test_level_fit_finds_the_frames_exposure_despite_something_in_front():
    """The frame's grey levels as a function of the reference's: gain 0.8, offset 20, with
    a fifth of the picture hidden by a bright coat."""
    ref, gray, ref_from_frame = _flat_patch_scene()
    gray[150:270, 300:420] = 200
    camera = CameraModel.ideal(1280, 720)
    gain, offset, spread = level_fit(gray.astype(np.float32), ReferencePyramid(ref), ref_from_frame,
                                     camera, camera.undistorted_camera_matrix())
    assert gain == pytest.approx(0.8, abs=0.05) and offset == pytest.approx(20, abs=4)
    assert spread < 6  # grey levels


@pytest.mark.parametrize(("coat", "level_ratio", "hidden"), [(None, 1.5, False), (90, 1.5, True),
                                                             (90, 0.0, False), (40, 1.5, False)])
def test_a_flat_patch_under_another_shade_is_hidden(coat, level_ratio, hidden):
    """A smooth coat (grey 90, as flat as the patch) in front of the reference's flat dark
    patch, which the frame shows at 36 (0.8 x 20 + 20): no correlation can judge it, and
    it is not busy; its shade, 2.5x the predicted level, tells it (unless the level check
    is off).  A coat of 40, near the predicted level, passes."""
    ref, gray, ref_from_frame = _flat_patch_scene()
    if coat is not None:
        gray[290 + 10:410 - 10, 540 + 10:660 - 10] = coat
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(level_ratio=level_ratio)
    s = patch_scores(gray, ReferencePyramid(ref), ref_from_frame, RawLattice(camera,
                     camera.undistorted_camera_matrix()), np.array([[600.0, 350.0], [450.0, 250.0]]), config)
    assert (s[0] < config.threshold) == hidden
    assert s[1] == pytest.approx(1.0, abs=0.01)  # on the texture, beside the coat


def test_firm_samples_are_those_at_a_share_of_the_median_located_frames_inliers():
    # frames' inliers: the median of the located ones (not the lost frame 4) is 90
    inliers = {"a": np.array([100, 90, 80, 70, 0, 95], np.int32)}
    status = {"a": np.array([1, 2, 2, 2, 0, 2], np.int8)}
    chosen = np.array([0, 0, 0, 0, -1])
    k_near = np.array([0, 2, 3, 5, 1])
    np.testing.assert_array_equal(firm_samples(["a"], chosen, inliers, status, k_near, 0, 0.8),
                                  [True, True, False, True, False])  # 72 and more
    np.testing.assert_array_equal(firm_samples(["a"], chosen, inliers, status, k_near, 0, 1.0),
                                  [True, False, False, True, False])


def test_scores_through_a_pinhole_lens_are_those_of_exact_undistortion():
    """Through the Neon's lens (scaled to 400x300), a picture seen in the frame scores
    the same with its patches' pixels interpolated on the lattice as with each pixel
    undistorted exactly (a tolerance of 0 takes every one exactly), by the frame's
    corners too; something in front scores low either way."""
    from gazemap.synth.make import NEON_LENS

    camera = NEON_LENS.scaled(400, 300)
    p = camera.undistorted_camera_matrix()
    ref = np.clip(cv2.GaussianBlur(np.random.default_rng(3).uniform(0, 255, (300, 400)).astype(np.float32),
                                   (0, 0), 2.0) * 4 - 384, 0, 255).astype(np.uint8)
    ref_from_und = np.array([[0.9, 0.05, 20.0], [-0.03, 0.95, 15.0], [0.0, 0.0, 1.0]])
    yy, xx = np.mgrid[0:300, 0:400]
    und = camera.undistorted_from_raw(np.column_stack([xx.ravel(), yy.ravel()]).astype(float), p)
    at = (und @ ref_from_und[:2, :2].T + ref_from_und[:2, 2]).astype(np.float32).reshape(300, 400, 2)
    gray = cv2.remap(ref, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderValue=(90,))
    gray[130:170, 180:220] = 200  # something in front
    gaze = np.array([[100.0, 80.0], [300.0, 220.0], [200.0, 150.0], [30.0, 25.0], [372.0, 280.0]])
    config = OcclusionConfig(radius_px=80.0)  # px@1280: a patch of 25 px here
    pyramid = ReferencePyramid(ref)
    lattice = RawLattice(camera, p)
    near = patch_scores(gray, pyramid, ref_from_und, lattice, gaze, config)
    exact = patch_scores(gray, pyramid, ref_from_und, lattice, gaze, replace(config, undistort_tol_px=0.0))
    np.testing.assert_allclose(near, exact, atol=0.005)
    assert (near[[0, 1, 3, 4]] > 0.9).all() and near[2] < config.threshold
