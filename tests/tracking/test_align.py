"""The reference aligned to a frame from where a homography puts it (gazemap.tracking.align):
by its corners, densely, and as a whole picture in a smear."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.references import Reference
from gazemap.tracking import align
from gazemap.tracking.align import distinctness, refine, whole_aligned
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.prepared import prepare_reference
from gazemap.tracking.state import RefState

from .scenes import (
    NUDGE,
    blobs,
    context,
    noise_texture,
    occluded_texture,
    off_ref_px,
    off_the_blob,
    picture_context,
    render,
    slanted,
    soft,
    texture_context,
)


@pytest.mark.parametrize("scale", [0.8, 0.4, 0.22])  # pyramid levels 0, 1 and 2
def test_refinement_is_unbiased_at_every_pyramid_level(scale):
    ref = noise_texture(512)
    frame_from_ref = slanted(scale)
    gray = render(ref, frame_from_ref, (1280, 720))
    prepared = prepare_reference(Reference("tex", ref), TrackerConfig())
    state = RefState(ref_from_undistorted=np.linalg.inv(frame_from_ref) @ NUDGE)
    assert refine(context(), prepared, state, gray)
    h = state.ref_from_undistorted
    # ref px; reading pyramid level L as if its pixels were area means shifts the whole
    # reference by (2^L - 1) / 2 px: 0.5 at level 1, 1.5 at level 2
    assert off_ref_px(h, frame_from_ref, np.array([[256.0, 256.0]])) < 0.15
    assert off_ref_px(h, frame_from_ref, np.array([[100.0, 100.0], [400.0, 400.0]])) < 0.5


@pytest.mark.parametrize("scale", [0.8, 0.4])
def test_dense_alignment_is_unbiased(scale):
    """The dense (ECC) alignment, used for smeared frames and where corners slide along
    edges: its correspondences sit on whole crop pixels, so their reference coordinates
    are read where their frame positions are (a grid at fractional positions read the
    maps one pixel early: up to 2.5 reference px off at scale 0.4)."""
    frame_from_ref = slanted(scale)
    ctx, prepared = texture_context()
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    nudge = np.array([[1, 0, 0.6], [0, 1, -0.4], [0, 0, 1.0]])
    state = RefState(ref_from_undistorted=np.linalg.inv(frame_from_ref) @ nudge)
    assert refine(ctx, prepared, state, gray, levels=3, blur=np.zeros(2))  # ECC only
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    assert off_ref_px(state.ref_from_undistorted, frame_from_ref, q) < 0.1 / scale  # a tenth of a frame px


@pytest.mark.parametrize("corners", [True, False])
def test_points_seeded_on_something_in_front_are_dropped(monkeypatch, corners):
    """After a dense alignment the tracked points are seeded on the frame: after the
    corners' alignment, polished, or where the corners fail (the dense fallback).  Those
    on a small occluder are dropped, as the warped reference does not confirm them (6 of
    160 lie on it without the check)."""
    ctx, prepared = texture_context()
    if not corners:
        monkeypatch.setattr(align, "align_corners", lambda *a: False)
    frame_from_ref = slanted(0.5)
    gray = occluded_texture(frame_from_ref)
    state = RefState(ref_from_undistorted=np.linalg.inv(frame_from_ref) @ NUDGE)
    assert refine(ctx, prepared, state, gray, polish=True)
    assert off_the_blob(state.raw)


@pytest.mark.parametrize("picture, max_shifted, kept", [
    (blobs, 0.8, True), (soft, 0.8, False), (soft, 1.0, True)])
def test_a_whole_picture_alignment_is_kept_only_where_it_is_pinned_down(picture, max_shifted, kept):
    """Started from the true pose, both pictures align to the smeared frame (correlation
    ~0.999); the soft one correlates almost as well shifted by a tenth of its size (0.93 of
    that), so it is not kept, unless ``whole_max_shifted`` lets any such alignment stand."""
    config = TrackerConfig(whole_max_shifted=max_shifted)
    ctx, _, prepared, gray, frame_from_ref = picture_context(picture, config)
    state = RefState()
    smear = np.array([-18.0, 0.0])
    assert whole_aligned(ctx, prepared, state, gray, np.linalg.inv(frame_from_ref), smear) == kept
    peak, _ = distinctness(ctx, prepared, state.ref_from_undistorted, gray, smear)
    assert peak > 0.99


def test_a_whole_picture_pass_that_loses_the_picture_is_not_kept(monkeypatch):
    """Each pass of the whole-picture alignment starts from the last; one that leaves the
    picture where it no longer correlates by ``blur_min_correlation`` (here 40 frame px
    off, as a soft picture may run) is dropped, and the alignment before it stands."""
    ctx, _, prepared, gray, frame_from_ref = picture_context(soft, TrackerConfig(whole_max_shifted=1.0))
    true_h = np.linalg.inv(frame_from_ref)
    off_h = true_h @ np.array([[1.0, 0.0, -40.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    poses = iter([true_h, off_h, off_h])

    def aligned(ctx, ref, s, gray, levels=2, blur=None, **kw):
        s.ref_from_undistorted = next(poses)
        return True

    monkeypatch.setattr(align, "refine", aligned)
    state = RefState()
    assert whole_aligned(ctx, prepared, state, gray, off_h, np.array([-18.0, 0.0]))
    np.testing.assert_allclose(state.ref_from_undistorted, true_h)
    assert next(poses, None) is None  # both passes were made


def test_a_smeared_picture_filling_the_view_is_aligned_on_a_bounded_view(monkeypatch):
    """A picture 1.2 times its size in view (a crop of 385k pixels), smeared by 12 px of
    horizontal motion: aligned densely on its view reduced to ``dense_max_px``, the smear
    reduced alike, and no full-size view made; it lands within a fifth of a frame pixel."""
    seen: list[int] = []
    ecc = align._ecc
    monkeypatch.setattr(align, "_ecc",
                        lambda ctx, warped, *a: seen.append(warped.size) or ecc(ctx, warped, *a))
    monkeypatch.setattr(align, "warp_reference", lambda *a: pytest.fail("a full-size view was made"))
    ctx, prepared = texture_context()
    frame_from_ref = slanted(1.2)
    frame_from_ref[:2, 2] = 60.0, 40.0
    sharp = render(noise_texture(512), frame_from_ref, (1280, 720))
    kernel = np.zeros((1, 13), np.float32)
    kernel[0, :] = 1 / 13
    gray = cv2.filter2D(sharp, -1, kernel)  # 12 px of motion, both ways about the middle
    nudge = np.array([[1, 0, 0.8], [0, 1, -0.6], [0, 0, 1.0]])
    state = RefState(ref_from_undistorted=np.linalg.inv(frame_from_ref) @ nudge)
    assert refine(ctx, prepared, state, gray, levels=3, blur=np.array([12.0, 0.0]))
    assert seen and max(seen) <= ctx.cfg.dense_max_px
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    assert off_ref_px(state.ref_from_undistorted, frame_from_ref, q) * 1.2 < 0.2  # frame px


@pytest.mark.parametrize("covered, gives_up", [(False, False), (True, True)])
def test_a_dense_polish_is_given_up_early_only_where_it_cannot_hold(monkeypatch, covered, gives_up):
    """A registration's dense polish from 1.5, 1 px off: where the picture is seen, the
    probe's 15 iterations correlate far above 0.7 and the alignment is run in full, its
    homography exactly the one without the probe.  Where something flat covers all but a
    strip of the picture, the probe correlates below 0.7: the polish fails after those
    15 iterations instead of running 60 and failing ``blur_min_correlation``."""
    frame_from_ref = slanted(0.8)
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    if covered:
        gray[150:560, 300:640] = 128
    start = np.linalg.inv(frame_from_ref) @ NUDGE
    runs: dict[int, list[int]] = {15: [], 1000: []}
    opencv = align._opencv_ecc
    outcome = {}
    for probe_iterations in (15, 1000):
        monkeypatch.setattr(align, "_opencv_ecc",
                            lambda *a, n=probe_iterations: runs[n].append(a[-1]) or opencv(*a))
        ctx, prepared = texture_context(TrackerConfig(dense_probe_iterations=probe_iterations))
        state = RefState(ref_from_undistorted=start.copy())
        held = align.refine_reduced(ctx, prepared, state, gray)
        outcome[probe_iterations] = held, state.ref_from_undistorted
    assert outcome[1000][0] == (not covered)
    assert outcome[15][0] == (not gives_up)
    np.testing.assert_array_equal(outcome[15][1], outcome[1000][1])
    # the reduced view's alignment (60 iterations at most), then 3 at full working size
    assert runs[1000] == [60, 3]
    assert runs[15] == ([15] if gives_up else [15, 60, 3])
