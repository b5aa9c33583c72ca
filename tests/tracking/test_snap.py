"""A tracked frame's homography re-estimated against the reference itself
(gazemap.tracking.snap): by its tracked points, densely, and on a bounded image where the
picture fills the view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.geometry import apply
from gazemap.tracking import align, snap, view
from gazemap.tracking.anchor import step_frame
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.points import seed_points
from gazemap.tracking.search import FrameFeatures
from gazemap.tracking.snap import snap_dense, snap_points
from gazemap.tracking.state import TRACKED, RefState
from gazemap.tracking.view import warp_at_points, warp_reduced, warp_reference

from .scenes import (
    FOLLOWED_FRAME_FROM_REF,
    drifted_view,
    followed_chunk,
    noise_texture,
    off_px,
    off_ref_px,
    render,
    smooth_texture,
    texture_context,
)


@pytest.mark.parametrize(("texture", "bound"), [(smooth_texture, 0.15), (noise_texture, 0.01)])
def test_tracked_homography_is_snapped_to_the_reference(texture, bound):
    """A tracked frame whose points have drifted gets its homography from those points
    aligned to the reference itself: from 0.55 frame px off to within 0.08-0.12 (smooth
    picture) and 0.005 (textured); without the high-pass 0.31 and 0.017."""
    ctx, prepared, frame_from_ref, gray, raw, state = drifted_view(texture)
    before = off_px(state, frame_from_ref)
    snap_points(ctx, prepared, state, gray, warp_reference(ctx, prepared, state.ref_from_undistorted, gray))
    assert before > 0.4 and off_px(state, frame_from_ref) < bound  # frame px
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)  # followed on as they were


def test_a_picture_filling_the_view_is_snapped_on_squares_around_its_points(monkeypatch):
    """The textured picture's drift seen four times as large (1024 px wide, past the
    frame's bottom): the crop around it holds more pixels than squares around its 160
    points in view would, so the snap warps the reference into those squares alone, and
    ends where it does on the whole crop: from 0.56 frame px off to 0.049 (0.048)."""
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 100.0], [100.0, 300.0]])  # in view
    squares: list[tuple] = []
    monkeypatch.setattr(view, "warp_at_points", lambda *a: squares.append(a) or warp_at_points(*a))
    off = []
    for whole in (False, True):
        ctx, prepared, frame_from_ref, gray, raw, state = drifted_view(noise_texture, scale=2.0)
        state.raw, state.ref = state.raw[raw[:, 1] < 700], state.ref[raw[:, 1] < 700]
        before = 2.0 * off_ref_px(state.ref_from_undistorted, frame_from_ref, q)  # frame px
        crop = warp_reference(ctx, prepared, state.ref_from_undistorted, gray) if whole else None
        snap_points(ctx, prepared, state, gray, crop)
        off.append(2.0 * off_ref_px(state.ref_from_undistorted, frame_from_ref, q))
    assert len(squares) == 1 and before > 0.5
    assert off[0] < 0.06 and abs(off[0] - off[1]) < 0.005


@pytest.mark.parametrize("noise_seed", [1, 2, 3])
@pytest.mark.parametrize(("texture", "bound"), [(smooth_texture, 0.09), (noise_texture, 0.06)])
def test_tracked_homography_is_aligned_densely(texture, bound, noise_seed):
    """The same frame aligned densely from the tracked homography, the vignetting's
    shading divided out: the smooth picture 0.06-0.07 frame px off where its corners leave
    0.08-0.12 (and 0.23-0.26 without dividing the shading out); the textured one 0.01-0.04,
    where its many corners do better (0.005). The tracked points are followed on as they
    were."""
    ctx, prepared, frame_from_ref, gray, raw, state = drifted_view(texture, noise_seed)
    assert snap_dense(ctx, prepared, state, warp_reference(ctx, prepared, state.ref_from_undistorted, gray))
    assert off_px(state, frame_from_ref) < bound
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)


@pytest.mark.parametrize("texture", [smooth_texture, noise_texture])
def test_dense_alignment_of_a_picture_filling_the_view_works_on_a_bounded_image(texture, monkeypatch):
    """A picture 620 px wide in view (385k crop pixels) is warped straight into the crop
    reduced to ``dense_max_px`` (131k), aligned there coarse to fine (first on 32k
    pixels, then at most ``dense_fine_iterations`` on the 131k), and lands within 0.1 %
    of its width; ECC never sees more."""
    seen: list[tuple[int, int]] = []
    ecc = align.ecc_homography

    def counted(template, image, mask, warp, iterations, *args):
        seen.append((template.size, iterations))
        return ecc(template, image, mask, warp, iterations, *args)

    monkeypatch.setattr(align, "ecc_homography", counted)
    ctx, prepared, frame_from_ref, gray, raw, state = drifted_view(texture, 1, scale=1.2)
    full = warp_reference(ctx, prepared, state.ref_from_undistorted, gray)
    assert full.crop.size > 2.5 * ctx.cfg.dense_max_px
    h = state.ref_from_undistorted
    view, small_from_crop = warp_reduced(ctx, prepared, h, gray, ctx.cfg.dense_max_px)
    assert ctx.cfg.dense_max_px * 0.98 < view.crop.size <= ctx.cfg.dense_max_px
    assert snap_dense(ctx, prepared, state, view, small_from_crop)
    assert len(seen) == 2
    assert seen[0][0] <= ctx.cfg.dense_coarse_px and seen[0][1] == ctx.cfg.snap_dense_iterations
    assert seen[1][0] == view.crop.size and seen[1][1] == ctx.cfg.dense_fine_iterations
    assert off_px(state, frame_from_ref) < 0.001 * 512 * 1.2  # frame px
    np.testing.assert_allclose(state.raw.reshape(-1, 2), raw, atol=1e-4)


def test_a_reduced_view_samples_the_full_views_maps_at_its_pixels():
    """The reduced view's reference coordinates are the full view's at the centres of the
    blocks its pixels average (``small_from_crop``), and its crop the full crop averaged."""
    ctx, prepared, _, gray, _, state = drifted_view(noise_texture, 1, scale=1.2)
    full = warp_reference(ctx, prepared, state.ref_from_undistorted, gray)
    view, small_from_crop = warp_reduced(ctx, prepared, state.ref_from_undistorted, gray, 40000)
    assert view.origin == full.origin and view.crop.size <= 40000
    hh, ww = view.crop.shape
    u, v = np.meshgrid(np.arange(0, ww, 7), np.arange(0, hh, 7))
    at = apply(np.linalg.inv(small_from_crop), np.column_stack([u.ravel(), v.ravel()]).astype(float))
    at = at.astype(np.float32)
    want_x = cv2.remap(full.mx, at[:, 0:1], at[:, 1:2], cv2.INTER_LINEAR)
    np.testing.assert_allclose(view.mx[v, u].ravel(), want_x.ravel(), atol=0.02)  # reference px
    np.testing.assert_array_equal(view.crop, cv2.resize(full.crop, (ww, hh), interpolation=cv2.INTER_AREA))
    assert warp_reduced(ctx, prepared, state.ref_from_undistorted, gray, full.crop.size)[1] is None


def test_dense_alignment_of_a_tracked_frame_fails_where_someone_is_in_front():
    """Where a third of the picture is hidden the warped reference does not correlate
    with the frame well enough: the tracked homography is left for the corner snap."""
    ctx, prepared, frame_from_ref, gray, _, state = drifted_view(smooth_texture)
    hidden = gray.copy()
    corners = apply(frame_from_ref, np.array([[0.0, 0.0], [511.0, 511.0]]))
    (x0, y0), (x1, y1) = corners.astype(int)
    hidden[y0:y1, x0:x0 + (x1 - x0) // 3] = noise_texture(720)[y0:y1, x0:x0 + (x1 - x0) // 3]
    h = state.ref_from_undistorted.copy()
    assert not snap_dense(ctx, prepared, state, warp_reference(ctx, prepared, h, hidden))
    np.testing.assert_array_equal(state.ref_from_undistorted, h)


@pytest.mark.parametrize(("snapping", "dense", "dense_works", "calls"), [
    (True, True, True, ["dense"]), (True, True, False, ["dense", "corners"]),
    (True, False, True, ["corners"]), (False, True, True, [])])
def test_tracked_frames_are_snapped_unless_turned_off(monkeypatch, snapping, dense, dense_works, calls):
    """A tracked frame is aligned densely, or by its corners where that fails or is off."""
    ctx, prepared = texture_context(TrackerConfig(snap=snapping, snap_dense=dense))
    gray = render(noise_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    snapped: list[str] = []
    monkeypatch.setattr(snap, "snap_points", lambda *a: snapped.append("corners"))
    monkeypatch.setattr(snap, "snap_dense", lambda *a: snapped.append("dense") or dense_works)
    state = RefState(ref_from_undistorted=np.linalg.inv(FOLLOWED_FRAME_FROM_REF))
    seed_points(ctx, prepared, state, gray)
    state.origin, state.origin_gray = state.raw.copy(), gray
    status, _ = step_frame(ctx, followed_chunk(ctx, gray), prepared, state, gray, gray,
                           FrameFeatures(ctx, gray, None))
    assert status == TRACKED and snapped == calls


def test_a_dense_snap_failing_frame_after_frame_rests_between_tries(monkeypatch):
    """Where the dense alignment fails ``dense_patience`` (3) frames in a row (a view
    with depth, someone who stays in front), the next ``dense_rest_frames`` (3) go to the
    corner snap straight away; then it is tried again, and where it holds it is tried on
    every frame as before."""
    ctx, prepared = texture_context(TrackerConfig(snap_dense=True, dense_patience=3, dense_rest_frames=3))
    gray = render(noise_texture(512), FOLLOWED_FRAME_FROM_REF, (1280, 720))
    holds = [False] * 10 + [True] * 3  # the dense alignment fails on frames 0-9, holds after
    tried: list[str] = []
    frame = [0]

    def dense(*_):
        tried.append("dense")
        return holds[frame[0]]

    monkeypatch.setattr(snap, "snap_dense", dense)
    monkeypatch.setattr(snap, "snap_points", lambda *a: tried.append("corners"))
    state = RefState(ref_from_undistorted=np.linalg.inv(FOLLOWED_FRAME_FROM_REF))
    per_frame = []
    for frame[0] in range(len(holds)):
        tried.clear()
        snap.snap_tracked(ctx, prepared, state, gray)
        per_frame.append("+".join(tried))
    fail, rest, ok = "dense+corners", "corners", "dense"
    assert per_frame == [fail, fail, fail, rest, rest, rest, fail, rest, rest, rest, ok, ok, ok]
