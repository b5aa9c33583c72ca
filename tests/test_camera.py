from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazemap.camera import THESIS_CAMERA, CameraModel, load_camera
from gazemap.errors import FormatError, MissingFileError
from gazemap.lattice import RawLattice
from gazemap.lens import fisheye_radius, fisheye_theta, fisheye_theta_max, solve_monotone

NEON = CameraModel("pinhole", 1600, 1200,
                   [[889.715, 0, 817.061], [0, 889.471, 612.895], [0, 0, 1]],
                   [-0.13114, 0.10892, -0.000152, -0.000253, -0.000028, 0.17152, 0.05018, 0.02558])


def _grid(cam: CameraModel, n: int = 60) -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(-0.5, cam.width - 0.5, n), np.linspace(-0.5, cam.height - 0.5, n))
    return np.column_stack([xs.ravel(), ys.ravel()])


def test_fisheye_projection_matches_opencv():
    rng = np.random.default_rng(1)
    rays = rng.normal(size=(500, 3))
    rays[:, 2] = np.abs(rays[:, 2]) + 0.8
    theta = np.arccos(rays[:, 2] / np.linalg.norm(rays, axis=1))
    rays = rays[theta < THESIS_CAMERA._fisheye_theta_max()]
    assert len(rays) > 300
    ours = THESIS_CAMERA.raw_from_rays(rays)
    ref, _ = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                       THESIS_CAMERA.camera_matrix, THESIS_CAMERA.dist_coeffs)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6)


def test_pinhole_projection_matches_opencv():
    rng = np.random.default_rng(2)
    xy = rng.uniform(-0.8, 0.8, size=(300, 2))
    ref, _ = cv2.projectPoints(np.column_stack([xy, np.ones(300)]).reshape(-1, 1, 3), np.zeros(3),
                               np.zeros(3), NEON.camera_matrix, NEON.dist_coeffs)
    np.testing.assert_allclose(NEON.raw_from_normalized(xy), ref.reshape(-1, 2), atol=1e-6)


@pytest.mark.parametrize("cam", [THESIS_CAMERA, NEON, THESIS_CAMERA.scaled(320, 180)])
def test_round_trip_over_whole_frame(cam):
    pts = _grid(cam)
    xy = cam.normalized_from_raw(pts)
    ok = np.isfinite(xy).all(axis=1)
    # only the extreme corners lie beyond the fold of the lens polynomial
    assert ok.mean() > 0.99
    assert np.abs(cam.raw_from_normalized(xy[ok]) - pts[ok]).max() < 0.01
    p = cam.undistorted_camera_matrix()
    und = cam.undistorted_from_raw(pts[ok], p)
    assert np.abs(cam.raw_from_undistorted(und, p) - pts[ok]).max() < 0.01


@pytest.mark.parametrize("cam", [THESIS_CAMERA, NEON])
def test_lattice_gives_each_node_its_undistorted_pixel(cam):
    """Grids read from the kept tiles, anywhere (across tiles, before the frame's first
    pixel and past its last), hold what undistorting their nodes gives: exactly for the
    pinhole model, whose solver works point by point; for the fisheye one within the
    last bits (its Newton iterations stop when all points of a call have converged)."""
    p = cam.undistorted_camera_matrix()
    lattice = RawLattice(cam, p, step=8, tile=16)
    rng = np.random.default_rng(3)
    for i0, j0, nx, ny in [(-13, -5, 40, 30), (0, 0, 1, 1), (cam.width // 8 - 1, cam.height // 8 - 17, 3, 20),
                           *((int(rng.integers(-2, cam.width // 8)), int(rng.integers(-2, cam.height // 8)),
                              int(rng.integers(1, 70)), int(rng.integers(1, 70))) for _ in range(20))]:
        xx, yy = np.meshgrid(8.0 * np.arange(i0, i0 + nx), 8.0 * np.arange(j0, j0 + ny))
        want = cam.undistorted_from_raw(np.column_stack([xx.ravel(), yy.ravel()]), p).reshape(ny, nx, 2)
        got = lattice.grid(i0, j0, nx, ny)
        assert got.shape == (ny, nx, 2)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        if cam.model == "pinhole":
            np.testing.assert_array_equal(got, want)
        else:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # a second read of a place comes from the kept tiles: the camera is not asked again
    calls = []

    class Counting:
        def undistorted_from_raw(self, pts, p):
            calls.append(len(pts))
            return cam.undistorted_from_raw(pts, p)

    fresh = RawLattice(cam, p, step=8, tile=16)
    fresh.camera = Counting()
    first = fresh.grid(-13, -5, 40, 30)
    assert calls  # computed once ...
    asked = len(calls)
    np.testing.assert_array_equal(fresh.grid(-13, -5, 40, 30), first)
    np.testing.assert_array_equal(fresh.grid(-12, -4, 20, 10), first[1:11, 1:21])  # ... then read
    assert len(calls) == asked


@pytest.mark.parametrize("cam", [THESIS_CAMERA, NEON])
def test_lattice_undistorts_points_within_its_tolerance_and_exactly_where_the_lens_bends_fast(cam):
    """Points anywhere on the frame come back within the tolerance asked for of what
    undistorting them gives (interpolated between the lattice's nodes, where a cell's
    centre says that holds); points off the frame, and those on the cells of the Neon's
    corners, where interpolation errs by over half a pixel, exactly.  A fisheye's points
    are undistorted exactly: its closed form costs less than interpolating."""
    p = cam.undistorted_camera_matrix()
    lattice = RawLattice(cam, p)
    rng = np.random.default_rng(5)
    corners = [[60.3, 40.6], [cam.width - 29.7, cam.height - 19.4]]
    off = [[-5.0, 40.0], [cam.width + 9.0, 80.0]]
    pts = np.vstack([rng.uniform([0, 0], [cam.width, cam.height], (20000, 2)), corners, off])
    want = cam.undistorted_from_raw(pts, p)
    got = lattice.at(pts, 0.05)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = np.isfinite(want).all(axis=1)
    if cam.model == "fisheye":
        np.testing.assert_array_equal(got, want)
        return
    assert 0 < np.hypot(*(got[ok] - want[ok]).T).max() <= 0.05 * 1.05  # the centre's test, not a bound
    np.testing.assert_array_equal(got[-2:], want[-2:])  # off the frame
    loose = lattice.at(pts, np.inf)  # every point interpolated
    err = np.hypot(*(loose[-4:-2] - want[-4:-2]).T)
    if cam is NEON:
        assert err.min() > 0.5  # px: interpolation fails there ...
        np.testing.assert_array_equal(got[-4:-2], want[-4:-2])  # ... so those are exact


def test_fisheye_rays_beyond_the_model_range_are_nan():
    theta_max = THESIS_CAMERA._fisheye_theta_max()
    inside = np.array([[np.sin(theta_max - 0.01), 0, np.cos(theta_max - 0.01)]])
    outside = np.array([[np.sin(theta_max + 0.05), 0, np.cos(theta_max + 0.05)]])
    assert np.isfinite(THESIS_CAMERA.raw_from_rays(inside)).all()
    assert np.isnan(THESIS_CAMERA.raw_from_rays(outside)).all()


@pytest.mark.parametrize("coeffs", [THESIS_CAMERA.dist_coeffs, [0.02, -0.01, 0.004, -0.001]])
def test_fisheye_angles_from_the_table_are_the_safeguarded_solve(coeffs):
    """The angle of each distorted radius, from the table and two Newton steps, is what
    the safeguarded solve gives (to 1e-12 rad) over the whole range, and NaN beyond it
    (NaN in, NaN out)."""
    coeffs = np.asarray(coeffs, np.float64)
    theta_max = fisheye_theta_max(tuple(coeffs.tolist()))
    end = fisheye_radius(np.array([theta_max]), coeffs)[0][0]
    theta_d = np.concatenate([np.linspace(0.0, 1.2 * end, 20001), [end, end + 1e-6, np.nan]])
    solved = solve_monotone(lambda t: fisheye_radius(t, coeffs), theta_d, theta_max)
    ours = fisheye_theta(theta_d, coeffs)
    assert np.array_equal(np.isnan(ours), np.isnan(solved))
    assert np.isnan(ours[-2:]).all() and np.isfinite(ours[theta_d <= end]).all()
    assert np.abs(ours - solved)[np.isfinite(solved)].max() < 1e-12


fisheye_coeffs = st.tuples(*[st.floats(-0.05, 0.05)] * 4)


@settings(max_examples=40, deadline=None)
@given(d=fisheye_coeffs, f=st.floats(300, 1200), x=st.floats(0, 1), y=st.floats(0, 1))
def test_fisheye_round_trip_property(d, f, x, y):
    cam = CameraModel("fisheye", 1280, 720, [[f, 0, 640], [0, f, 360], [0, 0, 1]],
                      np.array(d) + THESIS_CAMERA.dist_coeffs * 0.5)
    pt = np.array([[x * 1279, y * 719]])
    ray = cam.rays_from_raw(pt)
    central = np.hypot(pt[0, 0] - 640, pt[0, 1] - 360) / f < 0.6  # theta_d < 0.6 rad
    assert np.isfinite(ray).all() or not central  # only far out may lie beyond the fold
    if np.isfinite(ray).all():
        assert np.abs(cam.raw_from_rays(ray) - pt).max() < 0.01


@settings(max_examples=40, deadline=None)
@given(k1=st.floats(-0.4, 0.1), k2=st.floats(-0.1, 0.1), p=st.floats(-0.002, 0.002),
       x=st.floats(0, 1), y=st.floats(0, 1), n=st.sampled_from([4, 5, 8]))
def test_pinhole_round_trip_property(k1, k2, p, x, y, n):
    d = [k1, k2, p, -p, 0.0, 0.0, 0.0, 0.0][:n]
    cam = CameraModel("pinhole", 1280, 720, [[900, 0, 640], [0, 900, 360], [0, 0, 1]], d)
    pt = np.array([[x * 1280 - 0.5, y * 720 - 0.5]])
    xy = cam.normalized_from_raw(pt)
    central = abs(pt[0, 0] - 640) < 0.3 * 1280 and abs(pt[0, 1] - 360) < 0.3 * 720
    assert np.isfinite(xy).all() or not central
    if np.isfinite(xy).all():
        assert np.abs(cam.raw_from_normalized(xy) - pt).max() < 0.01


def test_undistortion_map_moves_pixels_where_points_go():
    cam = THESIS_CAMERA.scaled(640, 360)
    p = cam.undistorted_camera_matrix()
    img = np.zeros((360, 640), np.float32)
    raw = np.array([[500.0, 80.0]])
    img[80, 500] = 1.0
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    mx, my = cam.undistortion_maps(p, fixed_point=False)
    und = cv2.remap(img, mx, my, cv2.INTER_LINEAR)
    peak = np.array(np.unravel_index(np.argmax(und), und.shape)[::-1], float)
    assert np.abs(peak - cam.undistorted_from_raw(raw, p)[0]).max() <= 1.0


def test_scaled_keeps_pixel_centres():
    small = THESIS_CAMERA.scaled(640, 360)
    ray = np.array([[0.2, -0.1, 1.0]])
    big_px = THESIS_CAMERA.raw_from_rays(ray)
    small_px = small.raw_from_rays(ray)
    np.testing.assert_allclose((small_px + 0.5) * 2 - 0.5, big_px, atol=1e-9)


def test_json_round_trip(tmp_path):
    path = tmp_path / "camera.json"
    NEON.save(path)
    back = load_camera(path)
    assert back.model == "pinhole" and back.width == 1600
    np.testing.assert_array_equal(back.dist_coeffs, NEON.dist_coeffs)


def test_camera_file_errors(tmp_path):
    with pytest.raises(MissingFileError):
        load_camera(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FormatError, match="bad.json"):
        load_camera(bad)
    bad.write_text('{"model": "fisheye", "width": 10, "height": 10, "camera_matrix": '
                   '[[1,0,0],[0,1,0],[0,0,1]], "dist_coeffs": [0, 0]}')
    with pytest.raises(FormatError, match="4 coefficients"):
        load_camera(bad)


def test_model_is_taken_from_metadata_not_coefficient_count():
    with pytest.raises(ValueError):
        CameraModel("fisheye", 10, 10, np.eye(3), [0.1, 0, 0, 0, 0])
    cam = CameraModel("pinhole", 10, 10, np.eye(3), [0.1, 0, 0, 0])
    assert cam.model == "pinhole"
