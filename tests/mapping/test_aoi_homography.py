from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from gazemap.analysis import aoi_metrics
from gazemap.errors import FormatError
from gazemap.geometry import apply, inverse
from gazemap.mapping.aoi import AOI, assign, hit_table, load_aois, whole_image_aoi
from gazemap.mapping.timeline import located_positions, near_reference
from gazemap.references import Reference
from gazemap.tracking.homography import estimate, plausible


def test_whole_image_aoi_is_pixel_centre_normalization():
    a = whole_image_aoi("p", 200, 100)
    uv = a.coords(np.array([[-0.5, -0.5], [199.5, 99.5], [49.5, 24.5], [0.0, 0.0]]))
    np.testing.assert_allclose(uv, [[0, 0], [1, 1], [0.25, 0.25], [0.5 / 200, 0.5 / 100]], atol=1e-9)


def test_quadrilateral_aoi_coordinates_are_perspective():
    # a trapezoid: the midpoint of the unit square is where the diagonals cross
    a = AOI("t", "r", [[0, 0], [100, 0], [80, 50], [20, 50]])
    uv = a.coords(np.array([[50.0, 31.25]]))
    np.testing.assert_allclose(uv, [[0.5, 0.5]], atol=1e-9)
    assert AOI.inside(a.coords(np.array([[50.0, 10.0], [5.0, 45.0]]))).tolist() == [True, False]


def test_aoi_rejects_wrong_corner_order():
    with pytest.raises(ValueError, match="convex"):
        AOI("x", "r", [[0, 0], [0, 10], [10, 10], [10, 0]])  # counter-clockwise


def test_load_aois(tmp_path):
    f = tmp_path / "a.json"
    f.write_text(json.dumps({"aois": [{"name": "a", "corners": [[0, 0], [9, 0], [9, 9], [0, 9]]}]}))
    assert load_aois(f, ["ref"])[0]["reference"] == "ref"
    with pytest.raises(FormatError, match="must name its reference"):
        load_aois(f, ["r1", "r2"])
    f.write_text(json.dumps({"aois": [{"name": "a", "reference": "zz",
                                       "corners": [[0, 0], [9, 0], [9, 9], [0, 9]]}]}))
    with pytest.raises(FormatError, match="unknown reference"):
        load_aois(f, ["r1"])
    f.write_text(json.dumps({"aois": [{"name": "a", "corners": [[0, 0], [9, 0]]}]}))
    with pytest.raises(FormatError, match="four"):
        load_aois(f, ["r1"])
    f.write_text("[1, 2")
    with pytest.raises(FormatError, match="JSON"):
        load_aois(f, ["r1"])


def test_estimate_recovers_a_known_homography():
    rng = np.random.default_rng(0)
    ref_from_frame = np.array([[1.2, 0.1, -30.0], [-0.05, 0.9, 12.0], [1e-4, -2e-4, 1.0]])
    src = rng.uniform(0, 600, size=(200, 2))
    dst = apply(ref_from_frame, src)
    dst[:40] += rng.uniform(-80, 80, size=(40, 2))  # outliers
    est, inl = estimate(src, dst, 2.0, 10, 0.2)
    assert est.ok and est.inliers >= 155 and not inl[:40].all()
    np.testing.assert_allclose(apply(est.h, src[40:]), dst[40:], atol=1e-3)


def test_failed_estimate_is_a_value_with_a_reason():
    est, _ = estimate(np.zeros((3, 2)), np.zeros((3, 2)), 2.0, 10, 0.2)
    assert not est and est.reason == "too few matches"


@pytest.mark.parametrize("h, why", [
    (np.diag([1.0, 1.0, 1.0]), ""),
    (np.diag([-1.0, 1.0, 1.0]), "outline mirrored"),
    (np.diag([0.01, 0.01, 1.0]), "outline too small"),
    (np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.01, 0, 1.0]]), "reference straddles the horizon"),
    (np.array([[1.0, 0, 0], [0, 1.0, 0], [0.02, 0, 1.0]]), "view too oblique"),
    (np.array([[1.0, 0, 0], [0, 1.0, 0], [0.0019, 0, 1.0]]), ""),
])
def test_plausibility_rules(h, why):
    assert plausible(h, (400, 300), 1280, 0.02, 8.0) == why


def test_plausibility_judges_only_the_region_that_matters():
    # a keyframe (1280x720, f = 500) seen after the head turned 50 degrees: the keyframe's
    # far edge is behind the camera, the region of interest around its centre is not
    p = np.array([[500.0, 0, 640], [0, 500.0, 360], [0, 0, 1]])
    a = np.radians(50)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    frame_from_key = p @ rot @ np.linalg.inv(p)
    assert plausible(frame_from_key, (1280, 720), 1280, 0.02, 8.0) == "reference straddles the horizon"
    roi = np.array([[440.0, 260], [840, 260], [840, 460], [440, 460]])
    assert plausible(frame_from_key, (1280, 720), 1280, 0.02, 8.0, corners=roi) == ""


def test_a_reference_filling_the_view_is_judged_by_the_part_its_inliers_span():
    """A picture seen from a step away with the head turned: its far edge lies behind the
    camera's image plane, so the whole outline straddles the horizon; the part the
    homography's inliers span (in view) is a plausible view, and a mirrored homography is
    refused whatever its inliers."""
    p = np.array([[500.0, 0, 640], [0, 500.0, 360], [0, 0, 1]])
    a = np.radians(50)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    frame_from_ref = p @ rot @ np.linalg.inv(p)
    seen = np.array([[440.0, 260], [840, 260], [840, 460], [440, 460], [600, 300]])
    assert plausible(frame_from_ref, (1280, 720), 1280, 0.02, 8.0) == "reference straddles the horizon"
    assert plausible(frame_from_ref, (1280, 720), 1280, 0.02, 8.0, seen=seen) == ""
    mirrored = frame_from_ref @ np.array([[-1.0, 0, 1280], [0, 1, 0], [0, 0, 1]])  # about x = 640
    assert plausible(mirrored, (1280, 720), 1280, 0.02, 8.0, seen=seen) == "outline mirrored"
    assert plausible(frame_from_ref, (1280, 720), 1280, 0.02, 8.0, seen=seen[:3]) != ""  # too few


def test_gaze_is_blended_from_the_frames_around_it():
    # frame k translates by (10 k, 0): a sample 30 % of the way from frame 2 to 3
    hs = np.stack([np.array([[1, 0, 10.0 * k], [0, 1, 0], [0, 0, 1]]) for k in range(5)])
    und = np.array([[100.0, 50.0], [100.0, 50.0], [100.0, 50.0]])
    i0, i1 = np.array([2, 0, 3]), np.array([3, 1, 4])
    w = np.array([0.3, 0.0, 0.6])
    hs_missing = hs.copy()
    hs_missing[4] = np.nan
    out = located_positions(hs_missing, 0, i0, i1, w, und, np.array([True, True, True]))
    np.testing.assert_allclose(out[0], [123.0, 50.0])
    np.testing.assert_allclose(out[1], [100.0, 50.0])
    assert np.isnan(out[2]).all()  # nearer frame 4 is not located


def test_gaze_at_the_edge_of_a_located_run_follows_its_outermost_frames():
    # frame k translates by (10 k, 0) at times 0.1 k; frames 1 and 4 are not located.  A
    # sample 70 % of the way from frame 1 to 2 lies before the run 2..3: it moves on the
    # line through frames 3 and 2 (17, not frame 2's 20); one 20 % past frame 3 on the
    # line through 2 and 3 (32).  Without frame times the nearer frame is taken.
    hs = np.stack([np.array([[1, 0, 10.0 * k], [0, 1, 0], [0, 0, 1]]) for k in range(6)])
    hs[[1, 4]] = np.nan
    times = 0.1 * np.arange(6)
    und = np.array([[100.0, 50.0]] * 3)
    i0, i1, w = np.array([1, 3, 1]), np.array([2, 4, 2]), np.array([0.7, 0.2, 0.3])
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(3, bool), times)
    np.testing.assert_allclose(out[:2], [[117.0, 50.0], [132.0, 50.0]])
    assert np.isnan(out[2]).all()  # nearer the frame that is not located
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(3, bool))
    np.testing.assert_allclose(out[:2], [[120.0, 50.0], [130.0, 50.0]])


def test_gaze_follows_the_cubic_through_four_frames():
    # frame k at uneven times t_k is shifted by x(t_k) = 5 + 40 t - 30 t^2 + 80 t^3: a cubic,
    # so the four frames around a sample give its exact shift; a missing outer frame
    # falls back to the straight line between the two around it
    times = np.array([0.0, 0.034, 0.066, 0.101, 0.133, 0.166])

    def shift(t):
        return 5 + 40 * t - 30 * t**2 + 80 * t**3

    hs = np.stack([np.array([[1, 0, shift(t)], [0, 1, 0], [0, 0, 1]]) for t in times])
    und = np.array([[100.0, 50.0]] * 3)
    i0, i1 = np.array([2, 2, 4]), np.array([3, 3, 5])
    w = np.array([0.3, 0.8, 0.5])
    t = (1 - w) * times[i0] + w * times[i1]
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(3, bool), times)
    np.testing.assert_allclose(out[:2, 0], 100 + shift(t[:2]), atol=1e-9)
    linear = 100 + (1 - w[2]) * shift(times[4]) + w[2] * shift(times[5])
    np.testing.assert_allclose(out[2], [linear, 50.0])  # no frame after 5: the straight line
    hs[1] = np.nan  # frame 1 not located: samples between 2 and 3 are blended linearly
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(3, bool), times)
    np.testing.assert_allclose(out[0, 0], 100 + 0.7 * shift(times[2]) + 0.3 * shift(times[3]))


def test_where_a_frame_sees_the_corners_across_its_horizon_the_positions_decide():
    # frames 0-2 move the view by 10 px each; frame 3 sees the 100 x 100 picture's right
    # edge behind the camera (frame_from_ref's last row (-0.015, 0, 1)), so no outline
    # through the corners can be made: the sample halfway between frames 1 and 2 is
    # placed on the cubic through the gaze point's positions, frame 3's being x = 40,
    # (-100 + 9 * 110 + 9 * 120 - 40) / 16
    times = 0.1 * np.arange(4)
    und = np.array([[100.0, 50.0]])
    i0, i1, w = np.array([1]), np.array([2]), np.array([0.5])
    hs = np.stack([np.array([[1, 0, 10.0 * k], [0, 1, 0], [0, 0, 1]]) for k in range(4)])
    hs[3] = np.linalg.inv(np.array([[1, 0, 0], [0, 1, 0], [-0.015, 0, 1.0]]))
    np.testing.assert_allclose(apply(hs[3], und)[0, 0], 40.0)
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(1, bool), times, (100, 100))
    np.testing.assert_allclose(out[0, 0], 1930 / 16)


def test_a_singular_homography_is_inverted_to_nan_and_the_others_exactly():
    hs = np.array([[[2.0, 0, 10], [0, 1, -5], [0, 0, 1]], [[1.0, 0, 30], [0, 0, 0], [0, 0, 1]]])
    inv = inverse(hs)
    np.testing.assert_allclose(inv[0] @ hs[0], np.eye(3), atol=1e-12)
    assert np.isnan(inv[1]).all()
    assert np.isnan(inverse(hs[1])).all() and np.allclose(inverse(hs[0]), inv[0])


def test_a_frame_with_a_singular_homography_leaves_the_positions_to_decide():
    # frames 0-2 move the view by 10 px each; frame 3's homography is singular (a
    # degenerate estimate, as a peer's RANSAC can give): no outline through the corners
    # can be made from it, and the sample halfway between frames 1 and 2 is placed on the
    # cubic through the gaze point's positions, frame 3's being (130, 0):
    # ((-100 + 9 * 110 + 9 * 120 - 130) / 16, (-50 + 9 * 50 + 9 * 50 - 0) / 16)
    times = 0.1 * np.arange(4)
    und = np.array([[100.0, 50.0]])
    i0, i1, w = np.array([1]), np.array([2]), np.array([0.5])
    hs = np.stack([np.array([[1, 0, 10.0 * k], [0, 1, 0], [0, 0, 1]]) for k in range(4)])
    hs[3] = [[1, 0, 30], [0, 0, 0], [0, 0, 1]]
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(1, bool), times, (100, 100))
    np.testing.assert_allclose(out[0], [1840 / 16, 850 / 16])


def test_positions_far_outside_the_reference_are_not_near_it():
    # a position at x = 530 lies beyond a 100 px wide reference grown by three widths
    # (-300 .. 400), within a 150 px wide one (-450 .. 600)
    nodes = np.array([[[100.0, 50.0], [110.0, 50.0], [120.0, 50.0], [530.0, 50.0]]])
    assert not near_reference(nodes, (100, 100), 3.0)[0]
    assert near_reference(nodes, (150, 100), 3.0)[0]


# a 100 x 100 picture that grows and sweeps across the frame at 150 px per frame: each of
# its corners moves on a cubic in time
SWEEP_TIMES = np.array([0.0, 0.034, 0.066, 0.101, 0.133])
SWEEP_REF = np.array([[-0.5, -0.5], [99.5, -0.5], [99.5, 99.5], [-0.5, 99.5]])


def _sweep_seen(t):
    """The picture's corners in the frame at time ``t``."""
    grow = 1 + 2 * t + 8 * t**3
    return 300 + grow * (SWEEP_REF - 50) * [1.0, 1 + t] + [4500 * t - 6000 * t**2, 40 * t]


def _sweep_ref_from_frame(t):
    return cv2.getPerspectiveTransform(_sweep_seen(t).astype(np.float32),
                                       SWEEP_REF.astype(np.float32)).astype(float)


def _tilted_about_centre(ref_from_frame, tilt_x):
    """``ref_from_frame`` with frame 0's view tilted by ``tilt_x`` about the picture's
    centre in frame 0 (a perspective error that grows away from the centre)."""
    cx, cy = _sweep_seen(0.0).mean(axis=0)
    to_centre = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    tilt = np.array([[1, 0, 0], [0, 1, 0], [tilt_x, 0, 1.0]])
    return ref_from_frame @ np.linalg.inv(to_centre) @ tilt @ to_centre


def test_gaze_is_mapped_through_the_corners_where_its_own_time_puts_them():
    # the four frames around a sample give exactly where the sweeping picture's corners
    # are at the sample's time, and the sample is mapped through the homography from
    # those corners.  In frame 0 the sample's gaze point lies two widths off the
    # picture; there a perspective error of frame 0's homography (7 px at the picture's
    # corners) is ~80 px: through the cubic of the gaze point's positions the sample
    # lands 4 px off, through the corners 0.02 px
    times = SWEEP_TIMES
    hs = np.stack([_sweep_ref_from_frame(t) for t in times])
    i0, i1, w = np.array([1, 2]), np.array([2, 3]), np.array([0.5, 0.7])
    t = (1 - w) * times[i0] + w * times[i1]
    und = np.array([_sweep_seen(t[0]).mean(axis=0), [600.0, 420.0]])  # the picture's centre; off it
    truth = np.array([apply(_sweep_ref_from_frame(s), p[None])[0] for s, p in zip(t, und, strict=True)])
    out = located_positions(hs, 0, i0, i1, w, und, np.ones(2, bool), times, (100, 100))
    np.testing.assert_allclose(out, truth, atol=1e-3)  # the truth's homographies are float32's
    hs[0] = _tilted_about_centre(hs[0], 0.0025)
    assert np.abs(apply(hs[0], _sweep_seen(0.0)) - SWEEP_REF).max() > 5.0
    out = located_positions(hs, 0, i0[:1], i1[:1], w[:1], und[:1], np.ones(1, bool), times, (100, 100))
    assert np.hypot(*(out[0] - truth[0])) < 0.1
    positions = located_positions(hs, 0, i0[:1], i1[:1], w[:1], und[:1], np.ones(1, bool), times)
    assert np.hypot(*(positions[0] - truth[0])) > 3.0


def test_a_reference_region_is_the_box_around_its_mask():
    image = np.zeros((60, 100, 3), np.uint8)
    np.testing.assert_allclose(Reference("a", image).region,
                               [[-0.5, -0.5], [99.5, -0.5], [99.5, 59.5], [-0.5, 59.5]])
    mask = np.zeros((60, 100), np.uint8)
    mask[10:20, 30:50] = 255
    np.testing.assert_allclose(Reference("a", image, mask).region,
                               [[29.5, 9.5], [49.5, 9.5], [49.5, 19.5], [29.5, 19.5]])


def test_gaze_is_mapped_through_the_corners_of_the_region_the_homographies_are_measured_on():
    # the sweeping picture, frame 0 tilted about its centre: 0.9 px off on its middle
    # 20 x 20 px (a keyframe plane's region) but 33 px at the picture's corners; a
    # sample at the centre is placed through the region's corners within 0.01 px, through
    # the picture's within 0.03 px no more
    times = SWEEP_TIMES
    region = np.array([[39.5, 39.5], [59.5, 39.5], [59.5, 59.5], [39.5, 59.5]])
    hs = np.stack([_sweep_ref_from_frame(t) for t in times])
    hs[0] = _tilted_about_centre(hs[0], 0.008)
    t = 0.5 * (times[1] + times[2])
    und = apply(np.linalg.inv(_sweep_ref_from_frame(t)), np.array([[49.5, 49.5]]))
    truth = apply(_sweep_ref_from_frame(t), und)[0]
    args = (hs, 0, np.array([1]), np.array([2]), np.array([0.5]), und, np.ones(1, bool), times,
            (100, 100), 3.0)
    assert np.hypot(*(located_positions(*args, region)[0] - truth)) < 0.01
    assert np.hypot(*(located_positions(*args)[0] - truth)) > 0.03


def _nested_gaze() -> tuple[list[AOI], pd.DataFrame]:
    """A painting (outer, listed first) with a detail inside it, on reference r; samples
    in the detail, in the painting only, off both, and one not mapped."""
    painting = AOI("painting", "r", [[0, 0], [100, 0], [100, 100], [0, 100]])
    detail = AOI("detail", "r", [[20, 20], [60, 20], [60, 60], [20, 60]])
    xy = np.array([[40, 40], [40, 40], [80, 80], [150, 50], [40, 40]], np.float64)
    gaze = pd.DataFrame({"timestamp": np.arange(5) / 10, "frame": np.arange(5),
                         "status": ["mapped"] * 4 + ["occluded"], "reference": "r",
                         "ref_x": xy[:, 0], "ref_y": xy[:, 1], "confidence": 1.0})
    return [painting, detail], gaze


def test_nested_aois_each_get_their_hits_and_the_sample_the_innermost():
    aois, gaze = _nested_gaze()
    name, uv = assign(aois, gaze["reference"].to_numpy(object), gaze[["ref_x", "ref_y"]].to_numpy(),
                      (gaze["status"] == "mapped").to_numpy())
    assert list(name) == ["detail", "detail", "painting", "", ""]
    np.testing.assert_allclose(uv[:3], [[0.5, 0.5], [0.5, 0.5], [0.8, 0.8]])
    hits = hit_table(aois, gaze)
    assert list(zip(hits["sample"], hits["aoi"], strict=True)) == [
        (0, "painting"), (0, "detail"), (1, "painting"), (1, "detail"), (2, "painting")]
    np.testing.assert_allclose(hits["aoi_x"], [0.4, 0.5, 0.4, 0.5, 0.8])
    assert aois[0].holds(aois[1]) and not aois[1].holds(aois[0])
    assert aois[0].area == 10000 and aois[1].area == 1600


def test_metrics_count_a_nested_aoi_in_the_aoi_around_it():
    aois, gaze = _nested_gaze()
    gaze["aoi"] = ["detail", "detail", "painting", "", ""]
    fix = pd.DataFrame({"onset": [0.0, 0.2], "duration": [0.1, 0.05], "aoi": ["detail", "painting"]})
    m = aoi_metrics(gaze, fix, [("painting", "r"), ("detail", "r")], 0.0, hits=hit_table(aois, gaze),
                    held={"painting": {"detail"}, "detail": set()}).set_index("aoi")
    assert m.loc["painting", "dwell_time"] == pytest.approx(0.3) and m.loc["painting", "visits"] == 1
    assert m.loc["detail", "dwell_time"] == pytest.approx(0.2)
    assert (m.loc["painting", "fixation_count"], m.loc["detail", "fixation_count"]) == (2, 1)
