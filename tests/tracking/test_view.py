"""Where a reference lies in a frame (tracking/view.py): a picture seen from close by that
reaches past the undistorted view's horizon."""

from __future__ import annotations

import numpy as np

from gazemap.camera import THESIS_CAMERA
from gazemap.geometry import apply
from gazemap.references import Reference
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.prepared import prepare_reference
from gazemap.tracking.view import outline_raw, raw_of, seen_raw, warp_at_points, warp_reference

from .scenes import context, noise_texture

W, H = 600, 400  # the reference, px


def _wall_beside() -> tuple[np.ndarray, np.ndarray]:
    """A wall 1 m to the camera's left, seen along it: reference x runs from 0.6 m behind
    the camera (z < 0, past the pinhole view's horizon and out of the lens's sight) to
    2.4 m ahead, y over 1 m around the eye.  Returns ``ref_from_undistorted`` and the
    world point (camera frame, m) of reference pixels."""
    ctx = context(THESIS_CAMERA)
    # rows: camera x, y, z (m) of (u, v, 1)
    to_world = np.array([[0.0, 0.0, -1.0], [0.0, 1.0 / H, -0.5], [3.0 / W, 0.0, -0.6]])
    undistorted_from_ref = ctx.p @ to_world
    return np.linalg.inv(undistorted_from_ref), to_world


def test_points_behind_the_pinhole_plane_are_not_put_on_the_far_side():
    """Each outline point is where its ray meets the lens (NaN out of its sight), not where
    dividing by a negative depth would put it: on the view's right, across from the wall."""
    ctx = context(THESIS_CAMERA)
    ref_from_und, to_world = _wall_beside()
    u = np.linspace(0, W, 41)
    pts = np.column_stack([u, np.full_like(u, H / 2)])
    truth = THESIS_CAMERA.raw_from_rays(np.column_stack([pts, np.ones(len(pts))]) @ to_world.T)
    got = raw_of(ctx, ref_from_und, pts)
    assert np.array_equal(np.isnan(got), np.isnan(truth))
    assert np.isnan(got).any() and np.isfinite(got).any()
    np.testing.assert_allclose(got[np.isfinite(got)], truth[np.isfinite(truth)], atol=1e-6)
    behind = (np.column_stack([pts, np.ones(len(pts))]) @ to_world.T)[:, 2] < 0
    wrapped = THESIS_CAMERA.raw_from_undistorted(apply(np.linalg.inv(ref_from_und), pts[behind]), ctx.p)
    seen = wrapped[np.isfinite(wrapped).all(axis=1)]
    assert len(seen) and (seen[:, 0] > THESIS_CAMERA.width / 2).all()  # what dividing did


def test_the_crop_of_a_picture_reaching_out_of_sight_holds_all_of_it_in_view():
    """The picture fills the frame's left from its edge: the warped crop starts at the
    frame's left edge although the outline's points there are out of the lens's sight,
    and every crop pixel marked as the picture sees it."""
    ctx = context(THESIS_CAMERA, TrackerConfig())
    ref_from_und, _ = _wall_beside()
    prepared = prepare_reference(Reference("wall", np.dstack([noise_texture(W)[:H]] * 3)), TrackerConfig())
    assert np.isnan(outline_raw(ctx, prepared, ref_from_und)).any()
    raw = seen_raw(ctx, prepared, ref_from_und)
    assert (raw[:, 0] == 0.0).sum() > 10  # points of the frame's left edge see the picture
    gray = np.zeros((THESIS_CAMERA.height, THESIS_CAMERA.width), np.uint8)
    view = warp_reference(ctx, prepared, ref_from_und, gray)
    assert view is not None and view.origin[0] == 0
    inside = view.inside > 0
    assert inside[:, :40].mean() > 0.5  # the picture at the frame's left edge is in the crop
    mx, my = view.mx[inside], view.my[inside]
    assert ((mx >= 0) & (mx <= W) & (my >= 0) & (my <= H)).all()


def test_squares_around_points_hold_what_the_whole_view_holds_there():
    """The mosaic of squares around points (:func:`warp_at_points`) holds, at each square's
    pixels, the frame's pixels and the reference warped in and its coordinates as the
    crop around the whole picture (:func:`warp_reference`) has them at the same raw
    pixels; a square reaching past the frame's edge is masked there."""
    ctx = context(THESIS_CAMERA)
    prepared = prepare_reference(Reference("pic", np.dstack([noise_texture(W)[:H]] * 3)), TrackerConfig())
    frame_from_ref = np.array([[1.9, 0.1, 200.0], [-0.05, 1.4, 100.0], [0.0, 0.0, 1.0]])  # past the right
    ref_from_und = np.linalg.inv(frame_from_ref)
    gray = np.random.default_rng(4).integers(0, 256, (THESIS_CAMERA.height, THESIS_CAMERA.width), np.uint8)
    full = warp_reference(ctx, prepared, ref_from_und, gray)
    assert full is not None
    pts = np.array([[400.3, 300.6], [620.0, 410.2], [401.0, 302.0], [900.7, 500.4], [1270.0, 300.0]])
    view, offsets = warp_at_points(ctx, prepared, ref_from_und, gray, pts, half=24)
    assert view.crop.shape == (2 * 49, 3 * 49)  # rows of ceil(sqrt(5)) squares
    for k, (x, y) in enumerate(np.round(pts).astype(int)):
        top, left = (k // 3) * 49, (k % 3) * 49
        square = np.s_[top:top + 49, left:left + 49]
        np.testing.assert_array_equal(offsets[k], [x - 24 - left, y - 24 - top])
        if k == 4:  # reaches 15 px past the frame's right edge: masked there
            assert not view.inside[square][:, -15:].any() and view.inside[square][:, :20].all()
            continue
        x0, y0 = full.origin
        same = np.s_[y - 24 - y0:y + 25 - y0, x - 24 - x0:x + 25 - x0]
        np.testing.assert_array_equal(view.crop[square], gray[y - 24:y + 25, x - 24:x + 25])
        np.testing.assert_allclose(view.mx[square], full.mx[same], atol=1e-3)
        np.testing.assert_allclose(view.my[square], full.my[same], atol=1e-3)
        np.testing.assert_array_equal(view.image[square], full.image[same])
        np.testing.assert_array_equal(view.inside[square][8:-8, 8:-8], full.inside[same][8:-8, 8:-8])
