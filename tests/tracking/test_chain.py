"""The thesis's chained method: every rule of Figure 3.6 on hand-made transforms, the
central rectangle, correction and fallback, the matrix cache and the visualization."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from gazemap import open_recording
from gazemap.camera import THESIS_CAMERA
from gazemap.cli import main as cli
from gazemap.mapping import read_result, write_result
from gazemap.mapping.chain import chain_key, key_from_frames, map_chain, precompute
from gazemap.mapping.config import MapConfig
from gazemap.tracking.chain import (
    ChainConfig,
    PairCache,
    central_rectangle,
    enhance,
    rect_corners,
    valid_transform,
)
from gazemap.video import VideoReader
from gazemap.viz import write_chain_video
from gazemap.viz.chain_video import AMBER, BLUE, CYAN

RECT = (100, 200, 737, 286)  # the thesis's rectangle: thresholds unscaled


def _to(quad) -> np.ndarray:
    """The homography taking the rectangle's corners to ``quad``."""
    src = rect_corners(RECT).astype(np.float32)
    return cv2.getPerspectiveTransform(src, np.asarray(quad, np.float32)).astype(np.float64)


def _moved(dx: float = 0, dy: float = 0) -> np.ndarray:
    return _to(rect_corners(RECT) + [dx, dy])


def _ok(h: np.ndarray, prev: np.ndarray | None = None, thr: float = 20.0, rect=RECT) -> bool:
    return valid_transform(h, h if prev is None else prev, rect, thr)


# ----------------------------------------------------------------- Figure 3.6, rule by rule
def test_identity_and_small_motion_are_accepted():
    assert _ok(np.eye(3), np.eye(3))
    assert _ok(_moved(4, 0), np.eye(3))  # 4 corners x 4 px = 16 <= 20


def test_summed_corner_movement_against_the_previous_transform():
    assert not _ok(_moved(6, 0), np.eye(3), 20)  # 24 px > 20
    assert _ok(_moved(6, 0), np.eye(3), 40)  # the second round allows 40
    assert _ok(_moved(2.9, 2), np.eye(3), 20)  # |dx| + |dy| per corner: 4 x 4.9 = 19.6
    assert not _ok(_moved(3, 2.1), np.eye(3), 20)
    assert _ok(_moved(30, 0), _moved(26, 0), 20)  # continuity: only the change counts


def _corners(**shift):
    c = rect_corners(RECT).copy()
    for name, (dx, dy) in shift.items():
        c["ABCD".index(name)] += [dx, dy]
    return c


def test_slanted_sides_are_rejected():
    assert _ok(_to(_corners(A=(149, 0))))  # |Ax - Dx| = 149
    assert not _ok(_to(_corners(A=(151, 0))))
    assert not _ok(_to(_corners(C=(-151, 0))))  # |Bx - Cx|
    assert _ok(_to(_corners(B=(0, 99), C=(0, 99))))  # |Ay - By| = |Cy - Dy| = 99
    assert not _ok(_to(_corners(B=(0, 101), C=(0, 101))))
    assert not _ok(_to(_corners(A=(0, -101), D=(0, -101))))


def test_opposite_sides_must_stay_within_two_thirds_and_three_halves():
    # bottom side shrunk by 125 px at each end: slants 125 <= 150 but top / bottom = 736 / 486
    assert not _ok(_to(_corners(C=(-125, 0), D=(125, 0))))
    assert _ok(_to(_corners(C=(-100, 0), D=(100, 0))))  # 736 / 536 = 1.37
    # left side grown by 80 px at each end: slants 80 <= 100 but left / right = 445 / 285
    assert not _ok(_to(_corners(A=(0, -80), D=(0, 80))))
    assert _ok(_to(_corners(A=(0, -40), D=(0, 40))))  # 365 / 285 = 1.28
    # right side shrunk: left / right = 285 / 185 > 1.5
    assert not _ok(_to(_corners(B=(0, 50), C=(0, -50))))


def test_corners_out_of_order_are_rejected():
    c = rect_corners(RECT)
    mirrored = c[[1, 0, 3, 2]]  # B and A swapped, C and D swapped: a flipped frame
    assert not _ok(_to(mirrored))
    upside_down = c[[3, 2, 1, 0]]
    assert not _ok(_to(upside_down))


def test_thresholds_scale_with_the_central_rectangle():
    big = (0, 0, 2 * 737, 2 * 286)
    c = rect_corners(big).copy()
    c[0] += [250, 0]  # 250 px slant: within 2 x 150
    h = cv2.getPerspectiveTransform(rect_corners(big).astype(np.float32), c.astype(np.float32))
    assert valid_transform(h, h, big, 20.0)
    c[0] += [60, 0]  # 310 px: beyond 2 x 150
    h = cv2.getPerspectiveTransform(rect_corners(big).astype(np.float32), c.astype(np.float32))
    assert not valid_transform(h, h, big, 20.0)
    moved = cv2.getPerspectiveTransform(rect_corners(big).astype(np.float32),
                                        (rect_corners(big) + [9, 0]).astype(np.float32))
    assert valid_transform(moved, np.eye(3), big, 20.0)  # 36 px <= 2 x 20


# ----------------------------------------------------------------- 3.2 and 3.3.2
def test_central_rectangle_of_a_known_mask():
    valid = np.ones((60, 101), bool)
    valid[:10] = False
    valid[50:] = False
    valid[:, 95:] = False  # right edge cut: the rectangle stays centred on column 50
    assert central_rectangle(valid) == (6, 10, 89, 39)  # centred on pixel (50, 29): odd sides


def test_central_rectangle_at_the_thesis_calibration_holds_only_real_pixels():
    p = THESIS_CAMERA.undistorted_camera_matrix(1.0)
    maps = THESIS_CAMERA.undistortion_maps(p)
    valid = cv2.remap(np.full((720, 1280), 255, np.uint8), *maps, cv2.INTER_NEAREST,
                      borderMode=cv2.BORDER_CONSTANT) > 0
    x, y, w, h = central_rectangle(valid)
    assert valid[y: y + h, x: x + w].all()
    assert not valid[y - 1: y + h + 1, x: x + w].all()  # one row more on both sides fails
    assert (w, h) == (1267, 493)  # the thesis reports 737x286 (its OpenCV: see the module docs)


def test_enhancement_raises_local_contrast():
    x = np.tile(np.linspace(100, 120, 200), (100, 1)).astype(np.uint8)
    x[40:60, 90:110] += 4
    out = enhance(x, ChainConfig())
    assert out.shape == x.shape and out.dtype == np.uint8
    assert out[40:60, 90:110].mean() - out[20:30, 90:110].mean() > 4


# ----------------------------------------------------------------- the chain on a clip
@pytest.fixture(scope="module")
def keyframe_setup(small):
    kf = json.loads((small / "truth" / "keyframe_aois.json").read_text())
    return open_recording(small), kf["keyframe"], kf["aois"]


@pytest.fixture(scope="module")
def chained(keyframe_setup, tmp_path_factory):
    rec, key, aois = keyframe_setup
    cache = tmp_path_factory.mktemp("chaincache")
    return map_chain(rec, key, aois, cache_dir=cache), cache


def test_chain_maps_the_calm_clip(small, keyframe_setup, chained):
    import pandas as pd

    rec, key, aois = keyframe_setup
    result, _ = chained
    assert result.run["method"] == "chain" and result.run["features"] in ("SURF", "SIFT")
    hom = result.homographies[f"keyframe_{key}"]
    h_key = hom[hom["frame"] == key][[f"h{i}{j}" for i in range(3) for j in range(3)]].to_numpy()
    np.testing.assert_allclose(h_key.reshape(3, 3), np.eye(3), atol=1e-12)
    truth = pd.read_csv(small / "truth" / "gaze.csv", keep_default_na=False)
    names = {a["name"] for a in aois}
    ok = (result.gaze["confidence"] >= 0.6).to_numpy()
    pred = result.gaze["aoi"].to_numpy()[ok]
    want = np.where(truth["aoi"].isin(names), truth["aoi"], "")[ok]
    tp = np.sum((pred == want) & (want != ""))
    f1 = 2 * tp / (2 * tp + np.sum((pred != "") & (pred != want)) + np.sum((want != "") & (pred != want)))
    assert f1 > 0.8


def test_chain_maps_alike_whatever_opencv_drew_before(keyframe_setup):
    """FLANN's trees and RANSAC draw from OpenCV's random state; each pair is seeded, so a
    run does not depend on what the process did before it."""
    rec, key, aois = keyframe_setup
    section = (max(0, key - 12), min(rec.frame_count, key + 12))
    runs = []
    for seed in (1, 2):
        cv2.setRNGSeed(seed)
        cv2.randu(np.zeros(100), 0, 1)  # draw something
        runs.append(map_chain(rec, key, aois, frames=section).homographies[f"keyframe_{key}"])
    import pandas as pd

    pd.testing.assert_frame_equal(runs[0], runs[1])


def test_backtracking_carries_earlier_frames_to_the_keyframe():
    rng = np.random.default_rng(0)
    steps = np.tile(np.eye(3), (6, 1, 1))
    steps[1:, :2, 2] = rng.normal(0, 5, (5, 2))
    key_from = key_from_frames(steps, 3)
    np.testing.assert_allclose(key_from[3], np.eye(3))
    np.testing.assert_allclose(key_from[4], steps[4], atol=1e-12)  # key <- 4 is prev_from_cur of 4
    np.testing.assert_allclose(key_from[2], np.linalg.inv(steps[3]), atol=1e-12)
    np.testing.assert_allclose(key_from[0], np.linalg.inv(steps[1] @ steps[2] @ steps[3]), atol=1e-12)


def _poisoned(rec, chained, pairs):
    """Run again with some pair results replaced in the cache."""
    result, cache_dir = chained
    p = rec.camera.undistorted_camera_matrix(1.0)
    path = cache_dir / "chain" / f"{chain_key(rec, p, ChainConfig())}.csv"
    cache = PairCache(path)
    for (a, b), h in pairs.items():
        cache.put(a, b, h, 99)
    poisoned_dir = path.parent.parent.with_name(path.parent.parent.name + "_p")
    cache.path = poisoned_dir / "chain" / path.name
    cache.save()
    return poisoned_dir


def test_a_rejected_pair_is_corrected_through_nearby_frames(keyframe_setup, chained):
    rec, key, aois = keyframe_setup
    result, _ = chained
    k = 40
    wild = np.array([[1.0, 0.4, 80.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # a slanted side
    cache = _poisoned(rec, chained, {(k - 1, k): wild})
    again = map_chain(rec, key, aois, cache_dir=cache)
    name = f"keyframe_{key}"
    st = again.homographies[name]["status"].to_numpy()
    assert st[k] == "corrected" and st[k - 1] != "corrected"
    cols = [f"h{i}{j}" for i in range(3) for j in range(3)]
    corners = rect_corners(tuple(result.run["central_rectangle"]))[None].astype(np.float64)

    def pair(res):  # frame k -> frame k-1, the transform the chain took for frame k
        key_from = res.homographies[name][cols].to_numpy().reshape(-1, 3, 3)
        return cv2.perspectiveTransform(corners, np.linalg.inv(key_from[k - 1]) @ key_from[k])[0]

    # the pair put together through a nearby frame is nearly what the direct pair gave
    # (the wild pair is ~200 px off): composing two pair estimates, each RANSAC'd at 3 px,
    # adds their errors, largest at the far corners.  (Compared on the pair itself: the
    # next frames' direct pairs, checked for continuity against the corrected one, may be
    # corrected too, and the keyframe's view of frame k composes all of them.)
    pa, pb = pair(again), pair(result)
    assert np.abs(cv2.perspectiveTransform(corners, wild)[0] - pb).max() > 100.0
    assert np.abs(pa.mean(axis=0) - pb.mean(axis=0)).max() < 5.0
    assert np.abs(pa - pb).max() < 15.0


def test_without_any_acceptable_result_the_previous_transform_is_repeated(keyframe_setup, chained):
    rec, key, aois = keyframe_setup
    k = 40
    bad = {(k - 1, k): None}
    for step in range(1, 6):
        bad[(k - 1, k + step)] = None
        bad[(k - 1, k - 1 - step)] = None
    again = map_chain(rec, key, aois, cache_dir=_poisoned(rec, chained, bad))
    st = again.homographies[f"keyframe_{key}"]["status"].to_numpy()
    assert st[k] == "repeated"


def test_matrix_cache_is_reused_and_precompute_fills_it(keyframe_setup, chained, tmp_path, capsys):
    rec, key, aois = keyframe_setup
    result, cache = chained
    again = map_chain(rec, key, aois, cache_dir=cache)
    assert again.run["pairs_from_cache"] >= rec.frame_count - 1
    np.testing.assert_array_equal(again.gaze["aoi"], result.gaze["aoi"])
    n = precompute(rec, tmp_path, MapConfig())
    assert n >= rec.frame_count - 1
    other = map_chain(rec, 10, None, cache_dir=tmp_path, frames=(0, 60))
    assert other.run["pairs_from_cache"] == n and other.run["timings"]["registration_s"] < 5
    assert cli(["precompute", str(rec.metadata["root"]), "--cache-dir", str(tmp_path)]) == 0
    assert "frame-pair matrices cached" in capsys.readouterr().out


def test_cli_chain_needs_a_keyframe(small, tmp_path, capsys):
    ref = next((small / "references").glob("*.png"))
    assert cli(["map", str(small), "--reference", str(ref), "--method", "chain", "--out",
                str(tmp_path / "o")]) == 2
    assert "--keyframe" in capsys.readouterr().err


# ----------------------------------------------------------------- 3.3.4 visualization
def _patch(img, xy):
    x, y = int(round(xy[0])), int(round(xy[1]))
    return img[y - 1: y + 2, x - 1: x + 2].reshape(-1, 3).mean(axis=0)


def test_visualization_draws_rectangle_gaze_and_roi(keyframe_setup, chained, tmp_path):
    rec, key, _ = keyframe_setup
    result, _ = chained
    out = write_result(result, tmp_path / "out")
    result = read_result(out)
    path = write_chain_video(result, rec, tmp_path / "chain.mp4")
    x, y, w, h = result.run["central_rectangle"]
    p = np.asarray(result.run["undistorted_camera_matrix"])
    cols = [f"h{i}{j}" for i in range(3) for j in range(3)]
    hom = result.homographies[f"keyframe_{key}"][cols].to_numpy().reshape(-1, 3, 3)
    g = result.gaze
    sample = g[(g["confidence"] >= 0.9) & (g["frame"] > key)].iloc[0]
    frame = int(sample["frame"])
    und = rec.camera.undistorted_from_raw(result.scene_gaze.loc[[sample.name], ["x", "y"]].to_numpy(), p)[0]
    roi = result.aois[0].corners
    before = key - 30
    with VideoReader(path) as reader:
        img = reader.read(frame, gray=False)
        early = reader.read(before, gray=False)
    assert np.abs(_patch(img, (x + w // 2, y)) - CYAN).max() < 70
    assert np.abs(_patch(img, und) - BLUE).max() < 90
    edge = (roi[0] + roi[1]) / 2
    at_frame = cv2.perspectiveTransform(edge[None, None], np.linalg.inv(hom[frame]))[0, 0]
    assert np.abs(_patch(img, at_frame) - AMBER).max() < 70
    at_early = cv2.perspectiveTransform(edge[None, None], np.linalg.inv(hom[before]))[0, 0]
    assert np.abs(_patch(early, at_early) - AMBER).max() > 70  # before the keyframe: no ROI
