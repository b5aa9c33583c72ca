"""The workbench's JSON endpoints, on a running server over loopback."""

from __future__ import annotations

import json
import os
import time

import cv2
import numpy as np
import pandas as pd
import pytest

from gazemap.mapping import read_result

from .conftest import table_on_its_own_clock


def _mapped(client, rid: str) -> dict:
    status, job = client.post(f"/api/recordings/{rid}/run")
    assert status == 200, job
    for _ in range(600):
        status, view = client.get(f"/api/jobs/{job['id']}")
        if view["state"] != "running":
            break
        time.sleep(0.1)
    assert view["state"] == "done", view
    return view


def test_requests_without_the_token_are_refused(workbench):
    client, _ = workbench
    for path in ("/", "/api/project", "/api/recordings/r1/frames/0.jpg", "/app.js"):
        status, body = client.get(path, token=False)
        assert status == 403 and "token" in body["error"]
    client.token = "wrong"
    assert client.get("/api/project")[0] == 403


def test_paths_outside_the_folders_are_refused(workbench, tmp_path):
    client, project = workbench
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "secret.png").write_bytes(cv2.imencode(".png", np.zeros((32, 32, 3), np.uint8))[1].tobytes())
    (project / "link").symlink_to(outside)
    for path in ("../elsewhere", str(outside), "link", "rec/../../elsewhere"):
        status, body = client.get(f"/api/browse?path={path}")
        assert status == 403 and "outside the folders opened" in body["error"], path
        status, body = client.post("/api/recordings", {"path": path})
        assert status == 403, path
    status, rec = client.post("/api/recordings", {"path": "rec"})
    assert status == 200
    status, body = client.post(f"/api/recordings/{rec['id']}/references", {"path": "link/secret.png"})
    assert status == 403 and "outside" in body["error"]
    listing = client.get("/api/browse?path=")[1]
    assert listing["folders"] == [str(project)]
    inside = client.get(f"/api/browse?path={project}")[1]
    assert str(project / "rec") in inside["folders"] and str(project / "link") not in inside["folders"]


def test_a_recording_its_frames_and_gaze(workbench, small):
    client, project = workbench
    status, rec = client.post("/api/recordings", {"path": "rec"})
    assert status == 200 and rec["name"] == "rec"
    assert client.post("/api/recordings", {"path": "rec"})[1]["id"] == rec["id"]  # opened once
    info = client.get(f"/api/recordings/{rec['id']}/info")[1]
    assert info["frame_count"] == 90 and (info["width"], info["height"]) == (640, 360)
    assert info["problems"] == [] and info["frame_times"][0] == 0.0
    from gazemap.video import VideoReader

    with VideoReader(small / "scene.mp4") as reader:
        truth = reader.read(37, gray=False)
    for index in (37, 38, 12, 37):  # stepping on, seeking back, and from the kept images
        status, jpeg = client.get(f"/api/recordings/{rec['id']}/frames/{index}.jpg")
        img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (360, 640, 3)
        if index == 37:
            assert np.abs(img.astype(int) - truth).mean() < 3  # frame 37 exactly, JPEG aside
    status, body = client.get(f"/api/recordings/{rec['id']}/frames/90.jpg")
    assert status == 404 and "outside the video" in body["error"]
    gaze = client.get(f"/api/recordings/{rec['id']}/gaze?first=10&stop=12")[1]
    assert 6 <= len(gaze) <= 10 and {g["frame"] for g in gaze} == {10, 11}
    status, body = client.post("/api/recordings", {"path": "rec/references"})
    assert status == 400 and "not a recording" in body["error"]


def test_references_aois_run_and_results(workbench):
    client, project = workbench
    rid = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    assert "first" in client.post(f"/api/recordings/{rid}/run")[1]["error"]
    status, ref = client.post(f"/api/recordings/{rid}/references", {"path": "rec/references/coffee.png"})
    assert status == 200 and ref["name"] == "coffee"
    upload = (project / "rec" / "references" / "immunohistochemistry.png").read_bytes()
    status, up = client.call("POST", f"/api/recordings/{rid}/references?filename=slide.png", raw=upload,
                             content_type="application/octet-stream")
    assert status == 200 and up["name"] == "slide" and (project / "references" / "slide.png").is_file()
    status, bad = client.call("POST", f"/api/recordings/{rid}/references?filename=x.png", raw=b"not an image",
                              content_type="application/octet-stream")
    assert status == 400 and "not a readable image" in bad["error"]
    assert client.post(f"/api/recordings/{rid}/keyframe", {"frame": 3})[0] == 400  # photos already
    aoi = {"name": "middle", "corners": [[100, 100], [500, 100], [500, 300], [100, 300]]}
    assert client.put(f"/api/recordings/{rid}/aois/coffee", {"aois": [aoi]})[0] == 200
    assert client.put(f"/api/recordings/{rid}/aois/coffee", {"aois": [{"name": "x"}]})[0] == 400
    first = _mapped(client, rid)
    assert "from the cache" not in first["message"]
    result = client.get(f"/api/recordings/{rid}/result")[1]
    assert sorted(result["references"]) == ["coffee", "slide"]
    metrics = {m["aoi"]: m for m in result["aoi_metrics"]}
    assert set(metrics) == {"middle", "slide"} and metrics["slide"]["dwell_time"] > 1.0
    counts = read_result(project / "outputs" / "rec").run["status_counts"]
    assert result["status_counts"] == counts
    assert result["timeline"]["slide"]["status"].count("lost") < 10
    frame = int(np.argmax(np.array(result["timeline"]["slide"]["inliers"])))
    over = client.get(f"/api/recordings/{rid}/overlay/{frame}")[1]
    slide = next(r for r in over["references"] if r["name"] == "slide")
    assert len(slide["outline"]) == 49 and over["gaze"]
    assert client.get(f"/api/recordings/{rid}/heatmap/slide.png")[0] == 200
    assert client.get(f"/api/recordings/{rid}/heatmap/nothing.png")[0] == 404
    # other AOIs: every registration from the cache, and said so
    aoi2 = {"name": "left", "corners": [[0, 0], [300, 0], [300, 400], [0, 400]]}
    client.put(f"/api/recordings/{rid}/aois/coffee", {"aois": [aoi2]})
    second = _mapped(client, rid)
    assert "4 registration chunk(s) from the cache" in second["message"]
    names = {m["aoi"] for m in client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"]}
    assert names == {"left", "slide"}


def test_corrections_change_the_metrics_and_survive_a_rerun(workbench):
    client, project = workbench
    rid = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    client.post(f"/api/recordings/{rid}/references", {"path": "rec/references/immunohistochemistry.png"})
    _mapped(client, rid)
    fixations = client.get(f"/api/recordings/{rid}/fixations")[1]
    on = [f for f in fixations if f["reference"] == "immunohistochemistry"]
    assert on and all(f["correction"] is None for f in fixations)
    before = client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"][0]
    fix = on[0]
    status, body = client.put(f"/api/recordings/{rid}/corrections",
                              {"onset": fix["onset"], "offset": fix["offset"], "off_reference": True})
    assert status == 200 and len(body["corrections"]) == 1
    after = client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"][0]
    assert after["fixation_count"] == before["fixation_count"] - 1
    assert after["dwell_time"] < before["dwell_time"]
    out = project / "outputs" / "rec"
    kept = json.loads((out / "corrections.json").read_text())["corrections"]
    assert kept == [{"onset": fix["onset"], "offset": fix["offset"], "off_reference": True}]
    gaze = read_result(out).gaze  # the command line reads the same file
    span = gaze[(gaze["timestamp"] >= fix["onset"]) & (gaze["timestamp"] <= fix["offset"])]
    assert (span["status"].isin(["off_reference", "low_confidence"])).all()
    _mapped(client, rid)  # mapping again keeps the correction
    assert client.get(f"/api/recordings/{rid}/result")[1]["corrections"] == 1
    again = client.get(f"/api/recordings/{rid}/fixations")[1][fix["fixation"] - 1]
    assert again["correction"]["off_reference"]
    span = {"onset": fix["onset"], "offset": fix["offset"]}
    wrong = {**span, "reference": "nope", "x": 1, "y": 1}
    status, body = client.put(f"/api/recordings/{rid}/corrections", wrong)
    assert status == 400 and "no reference named 'nope'" in body["error"]
    client.put(f"/api/recordings/{rid}/corrections", {**span, "revert": True})
    restored = client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"][0]
    assert restored["fixation_count"] == before["fixation_count"]


def test_exports_and_the_project_file(workbench):
    client, project = workbench
    rid = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    client.post(f"/api/recordings/{rid}/keyframe", {"frame": 40})
    _mapped(client, rid)
    import io
    import zipfile

    for fmt, name in (("csv", "gaze.csv"), ("parquet", "gaze.parquet"), ("eyetrace", "keyframe_40.tsv")):
        status, data = client.get(f"/api/recordings/{rid}/export/{fmt}.zip")
        assert status == 200 and name in zipfile.ZipFile(io.BytesIO(data)).namelist(), fmt
    csv = zipfile.ZipFile(io.BytesIO(client.get(f"/api/recordings/{rid}/export/csv.zip")[1])).read("gaze.csv")
    assert len(pd.read_csv(io.BytesIO(csv))) == 360
    assert client.put("/api/project/view", {"recording": rid, "frame": 17})[0] == 200
    saved = json.loads((project / "gazemap_project.json").read_text())
    assert saved["view"] == {"recording": rid, "frame": 17}
    assert saved["recordings"][0]["references"] == [{"name": "keyframe_40", "kind": "keyframe", "frame": 40}]
    spec = client.get("/openapi.json")[1]
    assert "/api/recordings/{rid}/corrections" in spec["paths"]


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="needs symbolic links")
def test_symlinked_recording_outside_is_refused(workbench, small, tmp_path):
    client, project = workbench
    (project / "other").symlink_to(small)
    status, body = client.post("/api/recordings", {"path": "other"})
    assert status == 403


def test_a_job_can_be_cancelled_and_writes_nothing(workbench):
    client, project = workbench
    rid = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    client.post(f"/api/recordings/{rid}/references", {"path": "rec/references/coffee.png"})
    job = client.post(f"/api/recordings/{rid}/run")[1]
    assert client.post(f"/api/recordings/{rid}/run")[0] == 400  # one job a recording at a time
    assert client.post(f"/api/jobs/{job['id']}/cancel")[0] == 200
    for _ in range(600):
        view = client.get(f"/api/jobs/{job['id']}")[1]
        if view["state"] != "running":
            break
        time.sleep(0.05)
    assert view["state"] == "cancelled" and not (project / "outputs").exists()
    status, body = client.get(f"/api/recordings/{rid}/result")
    assert status == 404 and "not been mapped" in body["error"]


def test_accepted_fixations_change_nothing(workbench):
    client, project = workbench
    rid = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    client.post(f"/api/recordings/{rid}/references", {"path": "rec/references/immunohistochemistry.png"})
    _mapped(client, rid)
    before = client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"]
    fix = client.get(f"/api/recordings/{rid}/fixations")[1][0]
    span = {"onset": fix["onset"], "offset": fix["offset"]}
    client.put(f"/api/recordings/{rid}/corrections", {**span, "accepted": True})
    assert client.get(f"/api/recordings/{rid}/fixations")[1][0]["correction"]["accepted"]
    assert client.get(f"/api/recordings/{rid}/result")[1]["aoi_metrics"] == before
    assert client.get(f"/api/recordings/{rid}/scanpath/immunohistochemistry.png")[0] == 200


def test_a_gaze_table_is_opened_and_its_clock_lined_up(workbench, small):
    client, project = workbench
    native, folder = table_on_its_own_clock(project, small, 92.458)
    spec = {"gaze": "table/p01_gaze.tsv", "video": "table/world.mp4", "camera": "rec/camera.json",
            "columns": "time=t,x=gx,y=gy,confidence=q", "time_unit": "ms"}
    status, bad = client.post("/api/recordings", {**spec, "columns": "time=t,x=gx,y=nope"})
    assert status == 400 and "nope" in bad["error"] and "p01_gaze.tsv" in bad["error"]
    for outside in ({"gaze": "../p01_gaze.tsv"}, {"video": "../world.mp4"}, {"camera": "/etc/hostname"}):
        assert client.post("/api/recordings", {**spec, **outside})[0] == 403, outside
    status, rec = client.post("/api/recordings", spec)
    assert status == 200 and rec["name"] == "p01_gaze" and rec["generic"]["offset"] == 0.0
    rid = rec["id"]
    info = client.get(f"/api/recordings/{rid}/info")[1]
    assert info["offset"] == 0.0 and info["suggested_offset"] == pytest.approx(-92.458 - (
        native.gaze.timestamps[0] - native.frame_times[0]), abs=1e-6)
    assert any("--offset" in p for p in info["problems"])
    assert client.get(f"/api/recordings/{rid}/gaze?first=10&stop=12")[1] == []  # no gaze on the video's clock
    assert client.put(f"/api/recordings/{rid}/settings", {"offset": "soon"})[0] == 400
    # the true offset: the table's gaze is the native gaze on the same frames
    assert client.put(f"/api/recordings/{rid}/settings", {"offset": -92.458})[0] == 200
    info = client.get(f"/api/recordings/{rid}/info")[1]
    assert info["offset"] == -92.458 and info["suggested_offset"] is None and info["problems"] == []
    gaze = client.get(f"/api/recordings/{rid}/gaze?first=10&stop=12")[1]
    near = np.abs(native.gaze.timestamps[:, None] - native.frame_times[None, :]).argmin(axis=1)
    truth = native.gaze.xy[np.isin(near, [10, 11])]
    assert np.allclose([[g["x"], g["y"]] for g in gaze], truth, atol=1e-5)
    # one frame later: the samples of frame 10 are now drawn on frame 11
    later_offset = -92.458 + 1 / native.frame_rate
    assert client.put(f"/api/recordings/{rid}/settings", {"offset": later_offset})[0] == 200
    later = client.get(f"/api/recordings/{rid}/gaze?first=11&stop=12")[1]
    assert np.allclose([[g["x"], g["y"]] for g in later], native.gaze.xy[near == 10], atol=1e-5)
    # mapped at the offset set; the project and run.json keep it, the occlusion setting stays
    client.put(f"/api/recordings/{rid}/settings", {"occlusion": "off"})
    client.put(f"/api/recordings/{rid}/settings", {"offset": -92.458})
    assert client.post(f"/api/recordings/{rid}/references", {"path": "rec/references/coffee.png"})[0] == 200
    _mapped(client, rid)
    run = read_result(project / "outputs" / "p01_gaze").run
    assert run["generic"]["offset"] == -92.458 and run["generic"]["gaze"] == str(folder / "p01_gaze.tsv")
    assert run["config"]["occlusion_check"] == "off"
    assert client.get(f"/api/recordings/{rid}/result")[1]["offset"] == -92.458
    saved = json.loads((project / "gazemap_project.json").read_text())
    assert next(r for r in saved["recordings"] if r["id"] == rid)["generic"]["offset"] == -92.458
    # a recording folder has no offset to set
    other = client.post("/api/recordings", {"path": "rec"})[1]["id"]
    status, body = client.put(f"/api/recordings/{other}/settings", {"offset": 1.0})
    assert status == 400 and "gaze table" in body["error"]
    assert client.get(f"/api/recordings/{other}/info")[1]["offset"] is None


def test_a_gaze_table_aligned_by_its_frame_index_takes_no_offset(workbench, small):
    client, project = workbench
    native, folder = table_on_its_own_clock(project, small, 5000.0)
    table = pd.read_csv(folder / "p01_gaze.tsv", sep="\t")
    near = np.abs(native.gaze.timestamps[:, None] - native.frame_times[None, :]).argmin(axis=1)
    table.assign(world=near).to_csv(folder / "indexed.tsv", sep="\t", index=False)
    spec = {"gaze": "table/indexed.tsv", "video": "table/world.mp4",
            "columns": "time=t,x=gx,y=gy,frame=world", "time_unit": "ms"}
    status, rec = client.post("/api/recordings", spec)
    assert status == 200
    info = client.get(f"/api/recordings/{rec['id']}/info")[1]
    assert info["offset"] is None and info["suggested_offset"] is None
    assert not any("another clock" in p for p in info["problems"])  # the frame index lines it up
    status, body = client.put(f"/api/recordings/{rec['id']}/settings", {"offset": 1.0})
    assert status == 400 and "frame index" in body["error"]
