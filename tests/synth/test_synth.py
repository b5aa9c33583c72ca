from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pandas as pd
import pytest

from gazemap.camera import load_camera
from gazemap.errors import ConfigError
from gazemap.geometry import apply
from gazemap.synth import SynthOptions, scene_names, synthesize
from gazemap.synth.motion import Trajectory
from gazemap.synth.scenes import build_scene
from gazemap.synth.score import score_mapping, true_homographies
from gazemap.video import VideoReader, probe


def _poses(rec, kind):
    p = pd.read_csv(rec / "truth" / "poses.csv")
    p = p[p["kind"] == kind]
    rot = p[[f"r{i}{j}" for i in range(3) for j in range(3)]].to_numpy().reshape(-1, 3, 3)
    return p[["x", "y", "z"]].to_numpy(), rot


def _project(cam, pts_world, pos, rot):
    """Independent projection with OpenCV's own fisheye model."""
    cam_pts = (pts_world - pos) @ rot  # rot is world_from_camera
    out, _ = cv2.fisheye.projectPoints(cam_pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                       cam.camera_matrix, cam.dist_coeffs)
    return out.reshape(-1, 2)


def _world_point(scene, name, u, v):
    corners = np.array(next(p for p in scene["paintings"] if p["name"] == name)["corners_world"])
    return corners[0] + u * (corners[1] - corners[0]) + v * (corners[3] - corners[0])


def test_gaze_truth_reprojects_onto_recorded_gaze(calm_rec):
    cam = load_camera(calm_rec / "camera.json")
    scene = json.loads((calm_rec / "truth" / "scene.json").read_text())
    gaze = pd.read_csv(calm_rec / "gaze.csv")
    truth = pd.read_csv(calm_rec / "truth" / "gaze.csv", keep_default_na=False)
    pos, rot = _poses(calm_rec, "gaze")
    assert len(gaze) == len(truth) == len(pos)
    on = np.nonzero(truth["aoi"].to_numpy() != "")[0]
    assert len(on) > 0.5 * len(truth)
    for i in on[:: max(1, len(on) // 60)]:
        w = _world_point(scene, truth["aoi"][i], float(truth["aoi_x"][i]), float(truth["aoi_y"][i]))
        px = _project(cam, w[None], pos[i], rot[i])[0]
        np.testing.assert_allclose(px, gaze[["x", "y"]].to_numpy()[i], atol=1e-3)


def test_reference_pixels_follow_the_pixel_centre_convention(calm_rec):
    truth = pd.read_csv(calm_rec / "truth" / "gaze.csv", keep_default_na=False)
    row = truth[truth["aoi"] != ""].iloc[0]
    ref = cv2.imread(str(calm_rec / "references" / f"{row['aoi']}.png"))
    h, w = ref.shape[:2]
    assert float(row["ref_x"]) == pytest.approx(float(row["aoi_x"]) * w - 0.5)
    assert float(row["ref_y"]) == pytest.approx(float(row["aoi_y"]) * h - 0.5)


def test_rendered_frames_show_the_paintings_where_projection_puts_them(render):
    rec = render("calm", seconds=1.0, size=(640, 360))
    cam = load_camera(rec / "camera.json")
    scene = json.loads((rec / "truth" / "scene.json").read_text())
    frames = pd.read_csv(rec / "truth" / "frames.csv")
    pos, rot = _poses(rec, "frame")
    row = frames.sort_values("area_px").iloc[-1]
    name, f = row["reference"], int(row["frame"])
    ref = cv2.imread(str(rec / "references" / f"{name}.png")).astype(float)
    with VideoReader(rec / "scene.mp4") as r:
        img = r.read(f, gray=False).astype(float)
    rng = np.random.default_rng(0)
    uv = rng.uniform(0.1, 0.9, size=(400, 2))
    world = np.array([_world_point(scene, name, u, v) for u, v in uv])
    px = _project(cam, world, pos[f], rot[f])
    inside = (px[:, 0] > 2) & (px[:, 0] < cam.width - 3) & (px[:, 1] > 2) & (px[:, 1] < cam.height - 3)
    px, uv = px[inside], uv[inside]
    assert len(px) > 100
    seen = img[np.round(px[:, 1]).astype(int), np.round(px[:, 0]).astype(int)]
    ref_blur = cv2.GaussianBlur(ref, (0, 0), 3)
    expect = ref_blur[(uv[:, 1] * ref.shape[0]).astype(int), (uv[:, 0] * ref.shape[1]).astype(int)]
    err = np.abs(seen - expect).mean()
    control = np.abs(seen - expect[::-1]).mean()
    assert err < 0.5 * control


def test_keyframe_corners_are_projected_painting_corners(calm_rec):
    cam = load_camera(calm_rec / "camera.json")
    scene = json.loads((calm_rec / "truth" / "scene.json").read_text())
    key = json.loads((calm_rec / "truth" / "keyframe_aois.json").read_text())
    assert key["keyframe"] is not None and key["aois"]
    pos, rot = _poses(calm_rec, "frame")
    for aoi in key["aois"]:
        world = np.array(next(p for p in scene["paintings"] if p["name"] == aoi["name"])["corners_world"])
        np.testing.assert_allclose(_project(cam, world, pos[key["keyframe"]], rot[key["keyframe"]]),
                                   aoi["corners"], atol=1e-3)


def test_true_homographies_take_projected_painting_points_to_their_reference_pixels(calm_rec):
    """Points of each painting in view, projected into frames with OpenCV's own fisheye
    model and undistorted, land on their reference pixels (u W - 0.5, v H - 0.5); frames
    where none of the painting is in view have none."""
    cam = load_camera(calm_rec / "camera.json")
    p = cam.undistorted_camera_matrix(1.0)
    scene = json.loads((calm_rec / "truth" / "scene.json").read_text())
    frames = pd.read_csv(calm_rec / "truth" / "frames.csv")
    pos, rot = _poses(calm_rec, "frame")
    hs = true_homographies(calm_rec, p)
    assert set(hs) == {q["name"] for q in scene["paintings"]}
    uv = np.random.default_rng(1).uniform(0, 1, size=(50, 2))
    checked = 0
    for painting in scene["paintings"]:
        name = painting["name"]
        w, h = painting["reference_size"]
        view = frames[frames["reference"] == name].set_index("frame")["in_view_fraction"]
        located = np.isfinite(hs[name][:, 0, 0])
        assert len(located) == len(pos)
        assert not located[view.reindex(range(len(pos))).fillna(0).to_numpy() == 0].any()
        for f in np.nonzero(located)[0][::7]:
            world = np.array([_world_point(scene, name, u, v) for u, v in uv])
            und = cam.undistorted_from_raw(_project(cam, world, pos[f], rot[f]), p)
            np.testing.assert_allclose(apply(hs[name][f], und), uv * [w, h] - 0.5, atol=1e-3)
            checked += 1
    assert checked >= 10


def test_eye_stays_within_35_degrees_of_the_head(render):
    for scene in scene_names():
        rec = render(scene, seconds=1.5, size=(160, 90))
        truth = pd.read_csv(rec / "truth" / "gaze.csv")
        assert truth["eye_in_head_deg"].max() <= 35.0, scene


@pytest.mark.parametrize("scene", ["calm", "fast", "crowd", "walk", "walk_back", "closeup"])
def test_every_scene_renders_with_truth(render, scene):
    rec = render(scene, seconds=1.5, size=(160, 90))
    for name in ("scene.mp4", "gaze.csv", "camera.json", "scene_timestamps.csv", "truth/gaze.csv",
                 "truth/frames.csv", "truth/poses.csv", "truth/keyframe_aois.json",
                 "truth/scene.json"):
        assert (rec / name).is_file(), name
    assert len(list((rec / "references").glob("*.png"))) >= (1 if scene == "closeup" else 5)
    gaze = pd.read_csv(rec / "gaze.csv")
    assert 1 / np.median(np.diff(gaze["timestamp"])) >= 60


def test_scene_conditions():
    fast, secs = build_scene("fast", None, 0)
    traj = Trajectory(fast.plan, fast.path, secs, 0)
    speed = np.degrees(traj.angular_speed(np.arange(0, secs, 0.005)))
    assert 200 <= speed.max() <= 330
    assert fast.flashes and any(d.target is None for d in fast.plan)
    walk, secs = build_scene("walk", None, 0)
    assert secs >= 60 and walk.path.times[-1] >= 60
    assert len(walk.room.paintings) >= 8
    back, secs = build_scene("walk_back", None, 0)
    assert secs >= 60 and back.path.times[-1] >= 60
    xs = back.path.position(np.array([0.0, secs / 2, secs]))[:, 0]
    assert xs[0] == xs[2] == 1.0 and xs[1] > 10  # out along the wall and back
    fifth = [{d.target for d in back.plan if a <= d.start < b}
             for a, b in ((0, secs / 5), (0.8 * secs, secs))]
    assert fifth[0] & fifth[1]  # the first and the last fifth look at the same paintings
    crowd, _ = build_scene("crowd", None, 0)
    assert len(crowd.room.people) >= 8


def test_crowd_truth_reports_people_in_front_of_paintings(crowd_rec):
    truth = pd.read_csv(crowd_rec / "truth" / "gaze.csv", keep_default_na=False)
    hidden = truth[truth["surface"] == "person"]
    assert (truth.loc[truth["surface"] == "person", "aoi"] == "").all()
    assert len(hidden) > 0 and (hidden["hidden_aoi"] != "").any()


def test_rendering_is_deterministic(tmp_path):
    opt = SynthOptions(scene="calm", seconds=0.5, width=160, height=90, seed=3)
    a, b = synthesize(tmp_path / "a", opt), synthesize(tmp_path / "b", opt)
    for name in ("gaze.csv", "truth/gaze.csv", "truth/frames.csv", "scene_timestamps.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    with VideoReader(a / "scene.mp4") as ra, VideoReader(b / "scene.mp4") as rb:
        assert np.array_equal(ra.read(7), rb.read(7))
    c = synthesize(tmp_path / "c", SynthOptions(scene="calm", seconds=0.5, width=160, height=90,
                                                seed=4))
    assert (a / "gaze.csv").read_text() != (c / "gaze.csv").read_text()


_SCRIPT = """
from gazemap.synth import SynthOptions, make, synthesize
make._POOL_MIN_PIXELS = 0  # a small clip rendered as a large one would be
pool = make._worker_pool
make._worker_pool = lambda *a: print("pool", (got := pool(*a)) is not None) or got
{guard}synthesize({out!r}, SynthOptions(scene="calm", seconds=0.5, width=320, height=180))
"""


def test_a_script_without_a_main_guard_renders_in_process_to_the_same_clip(tmp_path):
    """A large clip is rendered by spawned workers, which re-import the calling script;
    one without a main guard must not hang but render the same frames here."""
    outs = {}
    for name, guard in (("bare", ""), ("guarded", 'if __name__ == "__main__":\n    ')):
        script = tmp_path / f"{name}.py"
        outs[name] = tmp_path / name
        script.write_text(_SCRIPT.format(guard=guard, out=str(outs[name])))
        done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                              timeout=240)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["pool", str(bool(guard))]  # workers only where guarded
    for name in ("scene.mp4", "gaze.csv", "truth/gaze.csv", "truth/frames.csv"):
        assert (outs["bare"] / name).read_bytes() == (outs["guarded"] / name).read_bytes(), name


@pytest.mark.parametrize(("source", "spec", "safe"), [
    ('from x import y\nif __name__ == "__main__":\n    y()\n', None, True),
    ("from x import y\ny()\n", None, False),
    ("from x import y\ny()\n", "a module run with -m", True),
])
def test_workers_are_spawned_only_where_the_main_script_would_not_run_again(tmp_path, monkeypatch,
                                                                             source, spec, safe):
    import types

    from gazemap.synth import make

    script = tmp_path / "script.py"
    script.write_text(source)
    main = types.ModuleType("__main__")
    main.__file__, main.__spec__ = str(script), spec
    monkeypatch.setitem(sys.modules, "__main__", main)
    assert make._spawn_safe() is safe


def test_bad_options_and_progress(tmp_path):
    with pytest.raises(ConfigError):
        synthesize(tmp_path / "x", SynthOptions(scene="nope"))
    with pytest.raises(ConfigError):
        synthesize(tmp_path / "x", SynthOptions(width=31))
    assert not (tmp_path / "x").exists()
    calls = []
    synthesize(tmp_path / "p", SynthOptions(seconds=0.3, width=160, height=90),
               lambda d, t: calls.append((d, t)))
    assert calls[-1] == (9, 9)


@pytest.mark.parametrize("scene", ["calm", "fast", "crowd", "walk", "walk_back", "closeup"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_eye_limit_and_fixations_over_whole_plans(scene, seed):
    sc, secs = build_scene(scene, None, seed)
    traj = Trajectory(sc.plan, sc.path, secs, seed)
    assert all(d.fixations for d in sc.plan)
    t = np.arange(0.0, secs, 0.02)
    pos, rot = traj.pose(t)
    eye = np.einsum("nji,nj->ni", rot, traj.gaze_world(t))
    assert np.degrees(np.arccos(np.clip(eye[:, 2], -1, 1))).max() <= 35.0


def test_scores_drift_overall_and_per_reference(tmp_path):
    # painting "a" is looked at first, "b" last; each keeps its own error (2 and 6 px on
    # 100 px wide references) except that b's last 40 samples are 12 px off
    n = 100
    t = np.arange(2 * n) / 100.0
    aoi = np.array(["a"] * n + ["b"] * n)
    (tmp_path / "truth").mkdir()
    pd.DataFrame({"timestamp": t, "aoi": aoi, "ref_x": 50.0, "ref_y": 40.0}).to_csv(
        tmp_path / "truth" / "gaze.csv", index=False)
    pd.DataFrame({"frame": [0, 0], "reference": ["a", "b"], "in_view_fraction": [1.0, 1.0]}).to_csv(
        tmp_path / "truth" / "frames.csv", index=False)
    gaze = pd.DataFrame({"timestamp": t, "aoi": aoi, "confidence": 1.0})
    off_b = np.r_[np.full(n - 40, 6.0), np.full(40, 12.0)]
    per_ref = {}
    for name, dx in (("a", np.full(n, 2.0)), ("b", off_b)):
        on = aoi == name
        x = np.full(2 * n, np.nan)
        x[on] = 50.0 + dx
        per_ref[name] = pd.DataFrame({"timestamp": t, "frame": 0, "visible": on.astype(int),
                                      "x": x, "y": np.where(on, 40.0, np.nan)})
    s = score_mapping(tmp_path, gaze, per_ref, {"a": 100, "b": 100})
    assert s["f1"] == 1.0 and s["located"] == 1.0
    assert s["drift_ratio"] == pytest.approx(12.0 / 2.0)  # first fifth all a, last fifth b's 12 px
    assert s["drift_per_reference"] == pytest.approx(np.median([1.0, 2.0]))  # a: 1, b: 12 / 6
    # "a" mapped alone: gaze on b is gaze on none of those mapped
    alone = score_mapping(tmp_path, gaze.assign(aoi=np.where(aoi == "a", "a", None)), {"a": per_ref["a"]},
                          {"a": 100})
    assert alone["f1"] == 1.0 and alone["tp"] == n and alone["fn"] == 0 and alone["median_err_pct"] == 2.0


def test_the_closeup_scene_fills_the_view_leaves_it_in_part_and_is_passed_in_front_of(render):
    rec = render("closeup", seconds=8.0, size=(320, 180), seed=1)
    frames = pd.read_csv(rec / "truth" / "frames.csv")
    share = frames["area_px"] / (320 * 180)
    assert share.max() > 0.65 and share.min() < 0.5  # near enough to fill most of the view, and farther
    assert (frames["in_view_fraction"] < 0.95).mean() > 0.2  # its edges leave the view
    hidden = frames["visible_fraction"] < frames["in_view_fraction"] - 0.02
    assert hidden.any()  # a passer-by in front
    truth = pd.read_csv(rec / "truth" / "gaze.csv", keep_default_na=False)
    assert 0.5 < (truth["aoi"] == "coffee").mean() < 1.0  # on it mostly, past its edges at times


@pytest.mark.parametrize(("lens", "size"), [("neon", (1600, 1200)), ("invisible", (1088, 1080))])
def test_device_lenses_render_at_their_own_size(tmp_path, lens, size):
    from gazemap.synth.make import LENSES

    out = synthesize(tmp_path / lens, SynthOptions(scene="calm", seconds=0.2, lens=lens))
    cam = json.loads((out / "camera.json").read_text())
    assert (cam["width"], cam["height"]) == size and cam["model"] == "pinhole"
    np.testing.assert_allclose(cam["camera_matrix"], LENSES[lens].camera_matrix)
    np.testing.assert_allclose(cam["dist_coeffs"], LENSES[lens].dist_coeffs)
    assert probe(out / "scene.mp4").width == size[0]
