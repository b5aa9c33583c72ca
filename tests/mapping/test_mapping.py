from __future__ import annotations

import json
import subprocess
import sys
import threading

import cv2
import numpy as np
import pandas as pd
import pytest

from gazemap import open_recording
from gazemap.errors import CancelledError, ConfigError, MissingFileError
from gazemap.geometry import apply
from gazemap.mapping import (
    AOI,
    keyframe_planes,
    load_aois,
    map_keyframe,
    map_recording,
    read_result,
    write_result,
)
from gazemap.mapping.keyframe import keyframe_aois
from gazemap.references import load_reference
from gazemap.synth.score import score_mapping

GAZE_COLUMNS = ["timestamp", "frame", "status", "aoi", "aoi_x", "aoi_y", "reference", "ref_x",
                "ref_y", "confidence"]


def _refs(rec_dir):
    return [load_reference(p) for p in sorted((rec_dir / "references").glob("*.png"))]


def test_maps_calm_clip_against_truth(small, mapped):
    result, refs = mapped
    s = score_mapping(small, result.gaze, result.per_reference, {r.name: r.size[0] for r in refs})
    assert s["f1"] >= 0.95
    assert s["located"] >= 0.9
    assert s["median_err_pct"] <= 0.6
    assert s["false_visible"] < 0.01


def test_one_row_per_input_sample_in_input_order(small, mapped):
    result, _ = mapped
    rec = open_recording(small)
    assert list(result.gaze.columns) == GAZE_COLUMNS
    np.testing.assert_array_equal(result.gaze["timestamp"], rec.gaze.timestamps)
    assert set(result.gaze["status"]) <= {"mapped", "not_visible", "occluded", "low_confidence",
                                          "outside_video"}
    low = rec.gaze.confidence < 0.6
    assert (result.gaze["status"][low] == "low_confidence").all()
    hits = result.gaze["aoi"].fillna("") != ""
    assert (result.gaze["status"][hits] == "mapped").all()


def test_whole_image_aoi_coordinates_follow_the_pixel_centre_rule(mapped):
    result, refs = mapped
    g = result.gaze[result.gaze["status"] == "mapped"].dropna(subset=["aoi_x"])
    sizes = {r.name: r.size for r in refs}
    w = g["reference"].map(lambda n: sizes[n][0]).to_numpy()
    np.testing.assert_allclose(g["aoi_x"], (g["ref_x"] + 0.5) / w, atol=1e-9)


def test_off_reference_and_not_visible_are_told_apart(small, mapped):
    """With every other sample's gaze moved to the frame's corner, off the painting in view,
    those samples are off the reference; not visible only where no reference is located."""
    from gazemap.recording import Gaze, Recording

    rec = open_recording(small)
    g = rec.gaze
    xy = g.xy.copy()
    xy[::2] = [320.0, 40.0]  # above the painting
    moved = Recording(rec.video_path, rec.frame_times, Gaze(g.timestamps, xy, g.confidence), rec.camera,
                      rec.metadata)
    result = map_recording(moved, mapped[1])
    st = result.gaze["status"].to_numpy()
    frame = result.gaze["frame"].to_numpy()
    located = np.any([(result.homographies[r.name].set_index("frame")["status"] != "lost")
                      .reindex(frame, fill_value=False).to_numpy() for r in mapped[1]], axis=0)
    off, none = st == "off_reference", st == "not_visible"
    assert off[::2].mean() > 0.8 and located[off].all() and not located[none].any()
    assert (result.gaze.loc[off, "reference"] == "").all()
    assert result.run["status_counts"]["off_reference"] == off.sum()


def test_outputs_and_round_trip(tmp_path, mapped):
    result, refs = mapped
    out = write_result(result, tmp_path / "out")
    back = pd.read_csv(out / "gaze.csv", keep_default_na=False)
    assert list(back.columns) == ["timestamp", "t", *GAZE_COLUMNS[1:]] and len(back) == len(result.gaze)
    # one clock: every table's t is its timestamp from the first frame, as run.json says
    run = json.loads((out / "run.json").read_text())
    t0 = run["time"]["first_frame_timestamp"]
    assert t0 == run["first_frame_time"]
    assert "t: seconds from the recording's first" in run["time"]["convention"]
    np.testing.assert_allclose(back["t"], back["timestamp"] - t0, atol=2e-6)
    for r in refs:
        per = pd.read_csv(out / r.name / "gaze.csv")
        assert list(per.columns) == ["timestamp", "t", "frame", "visible", "x", "y"]
        hom = pd.read_csv(out / r.name / "homographies.csv")
        assert list(hom.columns[:5]) == ["frame", "timestamp", "t", "status", "inliers"]
        assert [c for c in hom.columns[5:]] == [f"h{i}{j}" for i in range(3) for j in range(3)]
        assert hom["t"].iloc[0] == pytest.approx(0.0, abs=1e-9)  # the first frame's
    assert sum(run["status_counts"].values()) == len(result.gaze)
    assert "config" in run and run["method"] == "anchor"
    stages = run["timings"]
    assert set(stages) == {"reference_features_s", "decode_s", "registration_s", "mapping_s",
                           "total_s", "write_s"}
    assert all(v > 0 for v in stages.values())
    parts = sum(stages[k] for k in ("reference_features_s", "decode_s", "registration_s", "mapping_s"))
    assert parts == pytest.approx(stages["total_s"], rel=0.05)
    assert "write_s" not in result.run["timings"]  # the result itself is left as it was
    assert not list(tmp_path.glob(".*part"))
    again = read_result(out)
    pd.testing.assert_frame_equal(again.gaze, result.gaze, check_dtype=False, atol=1e-6)
    pd.testing.assert_frame_equal(again.scene_gaze, result.scene_gaze, check_dtype=False, atol=1e-6)
    assert again.aoi_hits is not None and len(again.aoi_hits) == (result.gaze["aoi"] != "").sum()
    pd.testing.assert_frame_equal(again.hits(), result.hits(), check_dtype=False, atol=1e-6)
    for r in refs:
        np.testing.assert_array_equal(again.references[[x.name for x in again.references]
                                                       .index(r.name)].image, r.image)
        pd.testing.assert_frame_equal(again.homographies[r.name], result.homographies[r.name],
                                      check_dtype=False, rtol=1e-8)
    assert [(a.name, a.reference) for a in again.aois] == [(a.name, a.reference) for a in result.aois]


def test_the_package_maps_from_image_paths_as_from_loaded_references(small, mapped, tmp_path):
    import gazemap

    result, refs = mapped
    paths = [str(r.path) for r in refs]
    again = gazemap.map_recording(gazemap.open_recording(small), paths, config=gazemap.MapConfig())
    assert [r.name for r in again.references] == [r.name for r in refs]
    pd.testing.assert_frame_equal(again.gaze, result.gaze)
    with pytest.raises(MissingFileError, match="reference image not found"):
        gazemap.map_recording(gazemap.open_recording(small), [tmp_path / "absent.png"])


def test_section_restricts_the_job(small):
    rec = open_recording(small)
    refs = _refs(small)
    res = map_recording(rec, refs, frames=(20, 50))
    inside = res.gaze["status"] != "outside_video"
    t = res.gaze["timestamp"]
    assert (t[inside] >= rec.frame_times[20] - 0.02).all() and (t[inside] <= rec.frame_times[49] + 0.02).all()
    assert (~inside).sum() > 0 and inside.sum() > 0
    assert len(res.homographies[refs[0].name]) == 30


def test_cache_makes_a_second_run_reuse_results(small, tmp_path, monkeypatch):
    """A second run with other AOIs reads every chunk from the cache and computes no
    reference's features (but for one followed on into the next chunk, none here)."""
    from gazemap.mapping import jobs

    rec = open_recording(small)
    refs = _refs(small)
    prepared: list[str] = []
    prepare = jobs.prepare_reference
    monkeypatch.setattr(jobs, "prepare_reference", lambda r, c: prepared.append(r.name) or prepare(r, c))
    first = map_recording(rec, refs, cache_dir=tmp_path)
    assert sorted(prepared) == sorted(r.name for r in refs)
    prepared.clear()
    aoi = AOI("left half", refs[0].name, [[0, 0], [refs[0].size[0] / 2, 0],
                                           [refs[0].size[0] / 2, refs[0].size[1]], [0, refs[0].size[1]]])
    second = map_recording(rec, refs, [aoi], cache_dir=tmp_path)
    assert first.run["chunks_from_cache"] == 0 and second.run["chunks_from_cache"] == 2  # its two halves
    assert prepared == [] and second.run["timings"]["reference_features_s"] == 0.0
    for r in refs:
        pd.testing.assert_frame_equal(first.homographies[r.name], second.homographies[r.name])
    assert set(second.gaze["aoi"].fillna("")) <= {"", "left half"}


def test_a_reference_maps_alike_alone_or_with_others_and_is_cached_on_its_own(small, tmp_path):
    rec = open_recording(small)
    refs = _refs(small)
    first = refs[0].name
    alone = map_recording(rec, refs[:1], cache_dir=tmp_path)
    together = map_recording(rec, refs, cache_dir=tmp_path)
    assert together.run["chunks_from_cache"] == 0 and together.run["reference_chunks_from_cache"] == 2
    pd.testing.assert_frame_equal(alone.homographies[first], together.homographies[first])
    fresh = map_recording(rec, refs)
    for r in refs:
        pd.testing.assert_frame_equal(fresh.homographies[r.name], together.homographies[r.name])
    pd.testing.assert_frame_equal(fresh.gaze, together.gaze)


def test_keyframe_mode_maps_onto_the_clicked_paintings(small):
    rec = open_recording(small)
    key = json.loads((small / "truth" / "keyframe_aois.json").read_text())
    res = map_keyframe(rec, key["keyframe"], key["aois"])
    name = f"keyframe_{key['keyframe']}"
    assert [r.name for r in res.references] == [name] and len(res.aois) == len(key["aois"])
    truth = pd.read_csv(small / "truth" / "gaze.csv", keep_default_na=False)
    names = {a.name for a in res.aois}
    conf = res.gaze["confidence"] >= 0.6
    t_aoi = truth["aoi"].where(truth["aoi"].isin(names), "")
    pred = res.gaze["aoi"].fillna("")
    agree = (pred == t_aoi)[conf].mean()
    assert agree >= 0.9
    both = conf & (pred != "") & (pred == t_aoi)
    du = np.abs(res.gaze["aoi_x"][both] - truth["aoi_x"][both].astype(float))
    assert np.median(du) < 0.01
    # a keyframe holds the video's noise and vignetting: no dense polish against it
    assert res.run["config"]["tracker"]["polish"] is False


def test_dense_alignments_follow_the_mode_unless_given(small, monkeypatch):
    """Left to the mode, the dense alignments are on against reference images and off
    against a keyframe; a value given is kept in keyframe mode too (not overwritten)."""
    from gazemap.mapping import keyframe
    from gazemap.mapping.config import MapConfig
    from gazemap.tracking.config import TrackerConfig

    rec = open_recording(small)
    key = json.loads((small / "truth" / "keyframe_aois.json").read_text())
    seen = []

    class Stop(Exception):
        pass

    def settings_only(rec, planes, aois, config, **kw):  # stands in for the mapping itself
        seen.append((config.tracker.polish, config.tracker.snap_dense))
        raise Stop

    monkeypatch.setattr(keyframe, "map_recording", settings_only)
    for tracker in (TrackerConfig(), TrackerConfig(polish=True), TrackerConfig(snap_dense=True)):
        with pytest.raises(Stop):
            keyframe.map_keyframe(rec, key["keyframe"], key["aois"], config=MapConfig(tracker=tracker))
    assert seen == [(False, False), (True, False), (False, True)]
    assert TrackerConfig().settled(keyframe=False) == TrackerConfig(polish=True, snap_dense=True)
    assert TrackerConfig(polish=False).settled(keyframe=False).polish is False


def test_keyframe_rois_are_planes_of_their_own(render, tmp_path):
    """The keyframe shows three paintings; the viewer turns between two of them.  One
    homography from the whole keyframe found the painting looked at in half of these
    samples (recall 0.50); a plane per ROI finds it in nearly all."""
    clip = render("calm", seconds=6.0, size=(480, 270), seed=0)
    rec = open_recording(clip)
    key = json.loads((clip / "truth" / "keyframe_aois.json").read_text())
    name = f"keyframe_{key['keyframe']}"
    res = map_keyframe(rec, key["keyframe"], key["aois"])
    assert sorted(res.run["planes"]) == sorted(a["name"] for a in key["aois"])
    truth = pd.read_csv(clip / "truth" / "gaze.csv", keep_default_na=False)
    t_aoi = truth["aoi"].where(truth["aoi"].isin(res.run["planes"]), "").to_numpy()
    on = (res.gaze["confidence"] >= 0.6).to_numpy() & (t_aoi != "")
    assert len(set(t_aoi[on])) >= 2
    assert (res.gaze["aoi"].to_numpy()[on] == t_aoi[on]).mean() >= 0.95
    assert set(res.gaze["reference"]) <= {"", name}
    # each frame's homography is that of the plane its gaze samples fell on
    hom = res.homographies[name].set_index("frame")
    hits = res.gaze[res.gaze["aoi"] != ""]
    looked = hits.groupby("frame")["aoi"].agg(lambda a: a.mode().iloc[0])
    assert (hom.loc[looked.index, "plane"] == looked).mean() >= 0.98
    # every plane's homographies, one row per plane and frame
    planes = res.planes[name]
    assert len(planes) == len(hom) * len(key["aois"])
    # the scene video draws each ROI with its own plane's homographies
    from gazemap.viz.video import aoi_homographies_by_frame, homographies_by_frame

    hcols = [f"h{i}{j}" for i in range(3) for j in range(3)]
    for a, (nums, hs) in aoi_homographies_by_frame(res, homographies_by_frame(res)):
        rows = planes[planes["plane"] == a.name]
        np.testing.assert_array_equal(nums, rows["frame"])
        np.testing.assert_array_equal(hs.reshape(-1, 9), rows[hcols].to_numpy())
    from gazemap.export import result_tables

    exported = result_tables(res)[f"{name}_planes"]
    pd.testing.assert_frame_equal(exported.drop(columns="t"), planes)
    np.testing.assert_allclose(exported["t"], planes["timestamp"] - res.run["first_frame_time"])
    write_result(res, tmp_path / "out")
    back = read_result(tmp_path / "out")
    pd.testing.assert_frame_equal(back.planes[name], planes, check_dtype=False)
    pd.testing.assert_frame_equal(back.homographies[name], res.homographies[name], check_dtype=False)


def test_planes_merge_into_the_keyframe_by_where_samples_fall():
    """Exact merge of two planes' results: a sample mapped on a plane keeps that plane's
    position; one on neither takes the located plane whose region is nearest there."""
    from gazemap.mapping.keyframe import KeyframePlanes, merge_planes
    from gazemap.mapping.result import MappingResult
    from gazemap.references import Reference

    img = np.zeros((100, 200, 3), np.uint8)
    key = Reference("keyframe_7", img)
    left = np.array([[10.0, 10], [60, 10], [60, 60], [10, 60]])
    right = left + [120, 0]
    aois = [AOI("a", "keyframe_7", left), AOI("b", "keyframe_7", right)]
    planes = [Reference("keyframe_7.plane0", img), Reference("keyframe_7.plane1", img)]
    kp = KeyframePlanes(7, key, aois, planes, [0, 1], [left, right], ["a", "b"])
    n = 4  # samples: on a, on b, between (nearer b's region), b unlocated and a far off
    t = np.arange(n) * 0.01
    xy_a = np.array([[30.0, 30], [150, 30], [100, 30], [-300, 30]])
    xy_b = np.array([[-50.0, 30], [140, 31], [101, 31], [np.nan, np.nan]])
    frame = [0, 1, 0, 0]
    per = {p.name: pd.DataFrame({"timestamp": t, "frame": frame,
                                 "visible": np.isfinite(xy).all(axis=1).astype(int),
                                 "x": xy[:, 0], "y": xy[:, 1]})
           for p, xy in zip(planes, (xy_a, xy_b), strict=True)}
    cols = {f"h{i}{j}": [float(i == j)] * 2 for i in range(3) for j in range(3)}
    homs = {planes[0].name: pd.DataFrame({"frame": [0, 1], "timestamp": [0.0, 0.033],
                                          "status": ["registered", "tracked"], "inliers": [50, 40], **cols}),
            planes[1].name: pd.DataFrame({"frame": [0, 1], "timestamp": [0.0, 0.033],
                                          "status": ["tracked", "tracked"], "inliers": [30, 10], **cols})}
    gaze = pd.DataFrame({"timestamp": t, "frame": frame, "status": ["mapped", "mapped", "not_visible",
                                                                          "not_visible"],
                         "aoi": ["a", "b", "", ""], "aoi_x": np.nan, "aoi_y": np.nan,
                         "reference": [planes[0].name, planes[1].name, "", ""],
                         "ref_x": [30.0, 140, np.nan, np.nan], "ref_y": [30.0, 31, np.nan, np.nan],
                         "confidence": 1.0})
    run = {"share_of_frames_located": {planes[0].name: 1.0, planes[1].name: 1.0},
           "registrations": {planes[0].name: 1, planes[1].name: 0}}
    merged = merge_planes(MappingResult(gaze, per, homs, planes, aois, run), kp)
    assert list(merged.gaze["reference"]) == ["keyframe_7", "keyframe_7", "", ""]
    pos = merged.per_reference["keyframe_7"]
    np.testing.assert_array_equal(pos[["x", "y"]].to_numpy(), [[30, 30], [140, 31], [101, 31], [-300, 30]])
    assert list(pos["visible"]) == [1, 1, 1, 1]
    hom = merged.homographies["keyframe_7"]
    # each frame takes the plane its samples fell on, not the one with the most inliers
    assert list(hom["plane"]) == ["a", "b"] and list(hom["inliers"]) == [50, 10]
    assert merged.run["planes"]["b"] == {"aois": ["b"], "share_of_frames_located": 1.0, "registrations": 0}
    assert len(merged.planes["keyframe_7"]) == 4


def test_cli_keyframe_mode_reports_each_plane(render, tmp_path, capsys):
    from gazemap.cli import main as cli

    clip = render("calm", seconds=6.0, size=(480, 270), seed=0)
    key = json.loads((clip / "truth" / "keyframe_aois.json").read_text())
    aois = tmp_path / "rois.json"
    aois.write_text(json.dumps({"aois": key["aois"]}))
    out = tmp_path / "o"
    assert cli(["map", str(clip), "--keyframe", str(key["keyframe"]), "--aois", str(aois), "--out",
                str(out), "--no-cache"]) == 0
    printed = capsys.readouterr().out
    assert "planes located in: " in printed and all(a["name"] in printed for a in key["aois"])
    name = f"keyframe_{key['keyframe']}"
    # the output's AOIs (undistorted keyframe pixels) read back as they were written
    again = load_aois(out / "aois.json", [name])
    assert [a["space"] for a in again] == ["reference"] * len(key["aois"])
    _, back = keyframe_aois(open_recording(clip), key["keyframe"], again)
    first = json.loads((out / "aois.json").read_text())["aois"]
    np.testing.assert_array_equal([a.corners for a in back], [a["corners"] for a in first])
    written = {p.name for p in (out / name).iterdir()}
    assert {"gaze.csv", "homographies.csv", "planes.csv", "reference.png"} <= written
    assert cli(["report", str(out)]) == 0
    report = (out / "report.html").read_text()
    assert "Each ROI's plane" in report
    assert all(f"<td>{a['name']}</td>" in report for a in key["aois"])
    aois.write_text(json.dumps({"aois": [{**key["aois"][0], "plane": 3}]}))
    assert cli(["map", str(clip), "--keyframe", str(key["keyframe"]), "--aois", str(aois), "--out",
                str(tmp_path / "o2"), "--no-cache"]) == 2
    assert "plane must be a name" in capsys.readouterr().err and not (tmp_path / "o2").exists()


def test_an_roi_inside_another_or_naming_its_plane_shares_it(small):
    rec = open_recording(small)
    key = json.loads((small / "truth" / "keyframe_aois.json").read_text())
    outer = key["aois"][0]
    c = np.asarray(outer["corners"])
    detail = {"name": "detail", "corners": ((c - c.mean(axis=0)) * 0.4 + c.mean(axis=0)).tolist()}
    toward_centre = np.sign(320 - c[:, 0].mean())  # the clip is 640 px wide
    beside = {"name": "label", "corners": (c + [toward_centre * np.ptp(c[:, 0]) * 1.3, 0]).tolist()}
    kp = keyframe_planes(rec, key["keyframe"], [detail, outer, beside])
    assert kp.plane_of == [0, 0, 1] and kp.plane_names == [outer["name"], "label"]
    kp = keyframe_planes(rec, key["keyframe"], [detail, outer, {**beside, "plane": "wall"},
                                                 {**outer, "name": "other", "plane": "wall"}])
    assert kp.plane_of == [0, 0, 1, 1] and kp.plane_names == [outer["name"], "wall"]
    off = {"name": "off", "corners": [[700, 10], [760, 10], [760, 60], [700, 60]]}  # right of the frame
    with pytest.raises(ConfigError, match="off"):
        keyframe_planes(rec, key["keyframe"], [outer, off])
    # a plane's mask is its ROIs grown by the margin, and nothing else of the keyframe
    mask = kp.planes[0].mask
    assert mask is not None
    ys, xs = np.nonzero(mask)
    und = kp.aois[1].corners
    grown = (und - und.mean(axis=0)) * 1.08 + und.mean(axis=0)  # a margin of 4 % on each side
    assert abs(xs.min() - grown[:, 0].min()) <= 1.5 and abs(xs.max() - grown[:, 0].max()) <= 1.5
    assert abs(ys.min() - grown[:, 1].min()) <= 1.5 and abs(ys.max() - grown[:, 1].max()) <= 1.5


def test_cancel_stops_cleanly(small, tmp_path):
    with pytest.raises(CancelledError):
        map_recording(open_recording(small), _refs(small)[:1], cancel=lambda: True,
                      cache_dir=tmp_path / "cache")
    assert not list((tmp_path / "cache").rglob("*.npz"))


def _chunked(workers: int):
    from gazemap.mapping.config import MapConfig
    from gazemap.tracking.config import TrackerConfig

    return MapConfig(tracker=TrackerConfig(chunk_frames=20), workers=workers)


def test_a_short_recording_is_shared_by_two_threads(small):
    """A recording shorter than two chunks is split into two halves where they are at
    least ``chunk_least_frames`` long, whatever the threads (so results do not depend on
    them): the 90 frames of ``small`` in two chunks of 45, each computed by its own
    thread."""
    from gazemap.mapping.config import MapConfig
    from gazemap.mapping.jobs import Job
    from gazemap.tracking.config import TrackerConfig

    cfg = TrackerConfig()  # chunks of 150 frames, halves of at least 20
    sizes = [cfg.chunk_size(n) for n in (1000, 300, 299, 144, 58, 40, 39, 38, 10)]
    assert sizes == [150, 150, 150, 72, 29, 20, 20, 150, 150]
    rec = open_recording(small)
    runs: list[tuple[list[int], str]] = []
    compute = Job._compute_run

    def logged(self, run, chunks, *args):
        runs.append((run, threading.current_thread().name))
        return compute(self, run, chunks, *args)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Job, "_compute_run", logged)
        result = map_recording(rec, _refs(small), config=MapConfig(workers=2))
    assert rec.frame_count == 90 and sorted(r for r, _ in runs) == [[0], [1]]
    assert len({name for _, name in runs}) == 2 and all(n.startswith("gazemap") for _, n in runs)
    assert (result.gaze["status"] == "mapped").mean() > 0.8


def test_chunks_computed_by_several_threads_give_the_same_results(small, tmp_path):
    """90 frames in chunks of 20, computed by three threads, each decoding its own runs
    of chunks: the same results as one thread computing them in order; all are cached.
    Progress counts each frame once as it is done, whichever thread did it.  OpenCV and
    BLAS run one thread of their own meanwhile, OpenCV as many as before after."""
    rec, refs = open_recording(small), _refs(small)
    one = map_recording(rec, refs, config=_chunked(1))
    from threadpoolctl import threadpool_info

    calls: list[tuple[int, int, str]] = []
    opencv: set[int] = set()
    blas: set[int] = set()

    def progress(done: int, total: int) -> None:
        calls.append((done, total, threading.current_thread().name))
        opencv.add(cv2.getNumThreads())
        blas.update(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    default = cv2.getNumThreads()
    cv2.setNumThreads(3)  # not 1, whatever the machine
    try:
        before = cv2.getNumThreads()
        many = map_recording(rec, refs, config=_chunked(3), cache_dir=tmp_path, progress=progress)
        after = cv2.getNumThreads()
    finally:
        cv2.setNumThreads(default)
    assert many.run["workers"] == 3 and len({t for *_, t in calls if t.startswith("gazemap")}) >= 2
    assert opencv == {1} and after == before and blas <= {1}
    assert [(d, t) for d, t, _ in calls] == [(d, 90) for d in range(1, 91)]
    pd.testing.assert_frame_equal(one.gaze, many.gaze)
    for r in refs:
        pd.testing.assert_frame_equal(one.homographies[r.name], many.homographies[r.name])
    assert len(list(tmp_path.rglob("chunk_*.npz"))) == 5 * len(refs)
    calls.clear()
    again = map_recording(rec, refs, config=_chunked(1), cache_dir=tmp_path,  # workers: not in the key
                          progress=lambda done, total: calls.append((done, total, "")))
    assert again.run["chunks_from_cache"] == 5 and calls == [(90, 90, "")]
    pd.testing.assert_frame_equal(one.gaze, again.gaze)


def test_a_job_of_one_run_holds_blas_to_one_thread_and_leaves_opencv_its_own(small):
    """One thread computing every chunk: BLAS runs one thread throughout (its idle
    threads spin, taking a core from the job), as many as before after; OpenCV keeps its
    own threads, which share out a lone chunk's filters."""
    from threadpoolctl import threadpool_info, threadpool_limits

    rec, refs = open_recording(small), _refs(small)
    blas: set[int] = set()
    opencv: set[int] = set()

    def progress(done: int, total: int) -> None:
        blas.update(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        opencv.add(cv2.getNumThreads())

    default = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        with threadpool_limits(2, user_api="blas"):
            map_recording(rec, refs, config=_chunked(1), progress=progress)
            after = {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    finally:
        cv2.setNumThreads(default)
    assert blas == {1} and after == {2} and opencv == {3}


def test_jobs_that_overlap_hold_opencv_to_one_thread_together():
    """The last job out puts back OpenCV's thread count from before the first came in,
    also when it ends with an error."""
    from gazemap.mapping.jobs import opencv_threads

    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        first = opencv_threads(1)
        first.__enter__()
        with pytest.raises(RuntimeError, match="a failed job"), opencv_threads(1):
            first.__exit__(None, None, None)  # the first job ends while the second runs
            assert cv2.getNumThreads() == 1
            raise RuntimeError("a failed job")
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(before)


def test_an_error_in_one_thread_stops_the_others_and_is_raised(small, tmp_path, monkeypatch):
    """Two threads: the first fails once the second is at work on chunk 2 (of runs 0-1,
    2-3, 4); the failure is raised as it is, the second stops mid-chunk, and nothing after
    the failure is computed or cached."""
    from gazemap.tracking.anchor import AnchorTracker

    run_chunk, started = AnchorTracker.run_chunk, threading.Event()

    def failing(self, frames, start, count, *args, **kw):
        if start == 0:
            assert started.wait(30)
            raise ValueError("chunk 0 failed")
        if start == 40:
            started.set()
        return run_chunk(self, frames, start, count, *args, **kw)

    monkeypatch.setattr(AnchorTracker, "run_chunk", failing)
    with pytest.raises(ValueError, match="chunk 0 failed"):
        map_recording(open_recording(small), _refs(small)[:1], config=_chunked(2),
                      cache_dir=tmp_path)
    assert not list(tmp_path.rglob("chunk_*.npz"))


def test_cancel_in_threads_stops_cleanly(small, tmp_path):
    """Cancelled from the worker threads: raised to the caller, nothing cached."""
    with pytest.raises(CancelledError):
        map_recording(open_recording(small), _refs(small)[:1], cancel=lambda: True,
                      config=_chunked(3), cache_dir=tmp_path)
    assert not list(tmp_path.rglob("chunk_*.npz"))


def test_bad_arguments(small):
    rec = open_recording(small)
    with pytest.raises(ConfigError):
        map_recording(rec, [])
    with pytest.raises(ConfigError):
        map_recording(rec, _refs(small)[:1], frames=(50, 20))
    with pytest.raises(ConfigError, match="workers"):
        _chunked(-1)


def test_cli_map_and_errors(small, tmp_path):
    ref = sorted((small / "references").glob("*.png"))[0]
    run = [sys.executable, "-m", "gazemap.cli", "map", str(small), "--no-cache"]
    ok = subprocess.run(run + ["--reference", str(ref), "--out", str(tmp_path / "o"),
                               "--start", "0.5", "--end", "1.5"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "o" / ref.stem / "homographies.csv").is_file()
    bad = subprocess.run(run + ["--reference", str(tmp_path / "none.png"), "--out",
                                str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and "none.png" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    aois = tmp_path / "a.json"
    aois.write_text('{"aois": [{"name": "a", "corners": [[0, 0], [1, 1]]}]}')
    bad = subprocess.run(run + ["--reference", str(ref), "--aois", str(aois), "--out",
                                str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode == 2 and "a.json" in bad.stderr
    assert not (tmp_path / "x").exists()


def test_people_in_front_are_reported_as_occluded(render):
    rec_dir = render("crowd", seconds=5.0, size=(640, 360), seed=1)
    refs = _refs(rec_dir)
    res = map_recording(open_recording(rec_dir), refs)
    truth = pd.read_csv(rec_dir / "truth" / "gaze.csv", keep_default_na=False)
    conf = res.gaze["confidence"] >= 0.6
    on_person = conf & (truth["surface"] == "person") & (truth["hidden_aoi"] != "")
    assert on_person.sum() >= 10
    status = res.gaze["status"][on_person]
    located = status.isin(["mapped", "occluded"])
    assert located.sum() >= 10  # where the painting is located, the person is reported
    # without the check every located one would be a hit; with it most are reported hidden
    assert (status[located] == "occluded").mean() >= 0.65
    on_painting = conf & (truth["aoi"] != "")
    assert (res.gaze["status"][on_painting] == "occluded").mean() <= 0.1
    assert (res.gaze["status"][on_painting] == "mapped").mean() >= 0.95  # half-hidden ones too
    hits = (res.gaze["status"] == "mapped") & conf & (res.gaze["aoi"] != "")
    assert (hits & on_person).sum() <= 0.05 * hits.sum()  # hardly an AOI hit on a person


def test_results_do_not_depend_on_what_ran_before(small):
    import cv2

    rec = open_recording(small)
    refs = _refs(small)
    first = map_recording(rec, refs, frames=(0, 45))
    cv2.setRNGSeed(12345)  # another job's random state, left behind
    m = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 48})
    m.add([np.random.default_rng(0).random((300, 128), np.float32)])
    m.train()
    again = map_recording(rec, refs, frames=(0, 45))
    pd.testing.assert_frame_equal(first.gaze, again.gaze)


def _h(table: pd.DataFrame, frame: int) -> np.ndarray:
    return table.loc[table["frame"] == frame, [f"h{i}{j}" for i in range(3) for j in range(3)]] \
        .to_numpy().reshape(3, 3)


def test_a_followed_reference_is_handed_over_to_the_next_chunk(small, monkeypatch):
    """Chunks of 30 frames; every chunk but the first is kept from searching, so it finds
    nothing itself (all lost without the hand-over): references followed to the end of
    the first chunk are followed on through the next, where the normal run has them."""
    import threading

    from gazemap.mapping.config import MapConfig
    from gazemap.tracking import anchor
    from gazemap.tracking.anchor import AnchorTracker
    from gazemap.tracking.config import TrackerConfig

    rec, refs = open_recording(small), _refs(small)
    cfg = MapConfig(tracker=TrackerConfig(chunk_frames=30))
    normal = map_recording(rec, refs, config=cfg)
    run_chunk, search_due = AnchorTracker.run_chunk, anchor.search_due
    later = threading.local()  # chunks run in threads of their own, one after another in each

    def no_search_after_the_first_chunk(self, frames, start, count, *args, **kw):
        later.chunk = start > 0
        return run_chunk(self, frames, start, count, *args, **kw)

    monkeypatch.setattr(AnchorTracker, "run_chunk", no_search_after_the_first_chunk)
    monkeypatch.setattr(anchor, "search_due",
                        lambda *a: False if getattr(later, "chunk", False) else search_due(*a))
    handed = map_recording(rec, refs, config=cfg)
    followed = 0
    for r in refs:
        a, b = normal.homographies[r.name], handed.homographies[r.name]
        located = (a["status"] != "lost").to_numpy()
        if not located[29]:
            assert (b["status"].iloc[30:60] == "lost").all()
            continue
        assert b["status"].iloc[30] == "tracked"
        centre = np.array([[r.size[0] / 2, r.size[1] / 2]])
        for f in np.nonzero(located[30:60] & (b["status"].iloc[30:60] != "lost").to_numpy())[0] + 30:
            frame_xy = apply(np.linalg.inv(_h(a, f)), centre)
            assert np.linalg.norm(apply(_h(b, f), frame_xy) - centre) < 0.01 * r.size[0]
            followed += 1
    assert followed >= 10


def test_occlusion_check_is_given_the_views_motion_into_each_frame(small, monkeypatch):
    """Every occlusion check gets the view's motion into its frame (a vector), so that it
    can look through motion blur; the small clip's view moves, so some are not zero."""
    from gazemap.mapping import jobs

    motions: list[np.ndarray] = []

    def spy(*args, **kw):
        motions.append(np.asarray(args[6] if len(args) > 6 else kw["motion"]))
        return patch_scores(*args, **kw)

    patch_scores = jobs.patch_scores
    monkeypatch.setattr(jobs, "patch_scores", spy)
    map_recording(open_recording(small), _refs(small))
    assert motions and all(m.shape == (2,) and np.isfinite(m).all() for m in motions)
    assert max(float(np.hypot(*m)) for m in motions) > 1.0
