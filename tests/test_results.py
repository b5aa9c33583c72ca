"""Results: fixations, AOI metrics, evaluation, exports, heatmaps, videos, report."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from gazemap.analysis import (
    FixationConfig,
    MetricsConfig,
    analyze,
    aoi_metrics,
    detect_fixations,
    evaluate,
    read_annotations,
    visits,
)
from gazemap.analysis.evaluate import table_row
from gazemap.camera import THESIS_CAMERA, CameraModel
from gazemap.cli import main as cli
from gazemap.export import JOURNAL_COLUMNS, eyetrace_tables, result_tables, write_eyetrace, write_tables
from gazemap.mapping import AOI, MappingResult, read_result, write_result
from gazemap.references import Reference
from gazemap.video import VideoReader, probe
from gazemap.viz import (
    density,
    render_heatmap,
    sample_density,
    write_reference_video,
    write_scene_video,
)
from gazemap.viz.heatmap import draw_number
from gazemap.viz.video import AOI_COLOUR, STATUS_COLOURS, project_to_raw


# ----------------------------------------------------------------- fixations
def _scene(points: list[tuple[float, float]], n: int, rate: float = 100.0,
           conf: np.ndarray | None = None) -> pd.DataFrame:
    """``n`` samples at each raw pixel position in turn."""
    xy = np.repeat(np.asarray(points, np.float64), n, axis=0)
    t = np.arange(len(xy)) / rate
    c = np.ones(len(xy)) if conf is None else conf
    return pd.DataFrame({"timestamp": t, "x": xy[:, 0], "y": xy[:, 1], "confidence": c})


POINTS = [(640.0, 360.0), (900.0, 300.0), (400.0, 500.0)]  # > 10 deg apart in the thesis camera


@pytest.mark.parametrize("method", ["ivt", "idt"])
def test_fixations_of_known_onset_and_duration(method):
    fx = detect_fixations(_scene(POINTS, 30), THESIS_CAMERA, config=FixationConfig(method=method))
    assert len(fx) == 3
    np.testing.assert_allclose(fx["onset"], [0.0, 0.30, 0.60], atol=1e-12)
    np.testing.assert_allclose(fx["duration"], [0.29, 0.29, 0.29], atol=1e-12)
    assert list(fx["samples"]) == [30, 30, 30]
    np.testing.assert_allclose(fx[["x", "y"]].to_numpy(), POINTS)
    centre = THESIS_CAMERA.rays_from_raw(np.array([POINTS[0]]))[0]
    az = np.degrees(np.arctan2(centre[0], centre[2]))
    assert fx["azimuth"].iloc[0] == pytest.approx(az, abs=1e-9)


def test_fixations_survive_noise_and_split_at_long_gaps():
    rng = np.random.default_rng(1)
    scene = _scene(POINTS[:1], 60)
    scene[["x", "y"]] += rng.normal(0, 0.5, (60, 2))  # ~0.04 deg
    fx = detect_fixations(scene, THESIS_CAMERA)
    assert len(fx) == 1 and fx["duration"].iloc[0] == pytest.approx(0.59)
    conf = np.ones(60)
    conf[20:30] = 0.1  # a 100 ms blink: longer than the 75 ms gap fill-in
    fx = detect_fixations(_scene(POINTS[:1], 60, conf=conf), THESIS_CAMERA)
    np.testing.assert_allclose(fx["onset"], [0.0, 0.30])
    np.testing.assert_allclose(fx["duration"], [0.19, 0.29])
    conf[20:30], conf[20:25] = 1.0, 0.1  # 50 ms: bridged
    assert len(detect_fixations(_scene(POINTS[:1], 60, conf=conf), THESIS_CAMERA)) == 1


def test_fixations_drop_short_ones_and_use_pixels_without_a_camera():
    fx = detect_fixations(_scene(POINTS, 5), THESIS_CAMERA)  # 40 ms each: below 60 ms
    assert fx.empty
    cam = CameraModel.ideal(1280, 720)
    fx = detect_fixations(_scene([(100, 100), (104, 100)], 30), cam,
                          config=FixationConfig(method="idt", dispersion_px=5))
    assert len(fx) == 1 and fx["samples"].iloc[0] == 60 and np.isnan(fx["azimuth"].iloc[0])
    fx = detect_fixations(_scene([(100, 100), (104, 100)], 30), cam,
                          config=FixationConfig(method="idt", dispersion_px=3))
    assert list(fx["samples"]) == [30, 30]


def test_fixation_takes_the_aoi_of_most_of_its_mapped_samples():
    scene = _scene(POINTS[:1], 20)
    mapped = pd.DataFrame({"status": ["mapped"] * 12 + ["not_visible"] * 8,
                           "aoi": ["A"] * 8 + [""] * 12, "reference": ["r"] * 12 + [""] * 8,
                           "aoi_x": np.linspace(0, 1, 20), "aoi_y": 0.5,
                           "ref_x": 10.0, "ref_y": np.arange(20.0)})
    fx = detect_fixations(scene, THESIS_CAMERA, mapped)
    row = fx.iloc[0]
    assert row["aoi"] == "A" and row["reference"] == "r"
    assert row["mapped_share"] == pytest.approx(0.6)
    assert row["ref_y"] == pytest.approx(5.5)  # median of the 12 mapped samples
    assert row["aoi_x"] == pytest.approx(np.median(np.linspace(0, 1, 20)[:8]))


# ----------------------------------------------------------------- AOI metrics
def _toy_gaze() -> pd.DataFrame:
    aoi = ["A", "A", "A", "B", "B", "", "A", "", "A", ""]
    status = ["mapped"] * 7 + ["low_confidence", "mapped", "mapped"]
    return pd.DataFrame({"timestamp": np.arange(10) / 10, "status": status, "aoi": aoi})


def test_dwell_time_and_visits_on_a_two_aoi_toy():
    g = _toy_gaze()
    v = visits(g, "A")
    np.testing.assert_allclose(v[["start", "end"]].to_numpy(), [[0.0, 0.3], [0.6, 0.9]])
    fix = pd.DataFrame({"aoi": ["A", "B", "A"], "onset": [0.05, 0.3, 0.6],
                        "duration": [0.2, 0.15, 0.25]})
    m = aoi_metrics(g, fix, [("A", "r"), ("B", "r"), ("C", "r")], section_start=0.0).set_index("aoi")
    assert m.loc["A", "dwell_time"] == pytest.approx(0.6)
    assert m.loc["A", "share_of_time"] == pytest.approx(0.6)
    assert (m.loc["A", "visits"], m.loc["A", "revisits"]) == (2, 1)
    assert m.loc["A", "fixation_count"] == 2
    assert m.loc["A", "time_to_first_fixation"] == pytest.approx(0.05)
    assert m.loc["A", "first_fixation_duration"] == pytest.approx(0.2)
    assert m.loc["A", "mean_fixation_duration"] == pytest.approx(0.225)
    assert m.loc["B", "dwell_time"] == pytest.approx(0.2) and m.loc["B", "visits"] == 1
    assert m.loc["C", "dwell_time"] == 0 and np.isnan(m.loc["C", "time_to_first_fixation"])
    # a blink longer than the visit gap ends the visit
    assert len(visits(g, "A", MetricsConfig(visit_gap_s=0.05))) == 3


# ----------------------------------------------------------------- evaluation
def _hand_result() -> MappingResult:
    t = np.arange(10) / 10
    aoi = ["A", "A", "A", "", "", "B", "B", "", "", ""]
    gaze = pd.DataFrame({"timestamp": t, "frame": np.arange(10), "status": "mapped", "aoi": aoi,
                         "aoi_x": 0.5, "aoi_y": 0.5, "reference": "r", "ref_x": 1.0, "ref_y": 1.0,
                         "confidence": 1.0})
    hom = pd.DataFrame({"frame": np.arange(10), "timestamp": t, "status": "registered", "inliers": 50})
    ref = Reference("r", np.zeros((20, 20, 3), np.uint8))
    sq = [[0, 0], [10, 0], [10, 10], [0, 10]]
    return MappingResult(gaze, {}, {"r": hom}, [ref], [AOI("A", "r", sq), AOI("B", "r", sq)],
                         {"first_frame_time": 0.0})


def test_evaluation_table_on_a_hand_made_annotation(tmp_path):
    path = tmp_path / "ann.csv"
    path.write_text("aoi,start,end\nA,0.0,0.15\nB,0.5,0.75\n")
    table = evaluate(_hand_result(), read_annotations(path)).set_index("aoi")
    assert tuple(table.loc["A", ["tp", "fp", "fn", "tn"]]) == (2, 1, 0, 7)
    assert tuple(table.loc["B", ["tp", "fp", "fn", "tn"]]) == (2, 0, 1, 7)
    o = table.loc["overall"]
    assert tuple(o[["tp", "fp", "fn", "tn"]]) == (4, 1, 1, 14)
    assert o["precision"] == pytest.approx(0.8) and o["recall"] == pytest.approx(0.8)
    assert o["true_negative_rate"] == pytest.approx(14 / 15)
    assert o["balanced_accuracy"] == pytest.approx((0.8 + 14 / 15) / 2)
    assert o["predicted_positive_rate"] == pytest.approx(0.25)
    path.write_text("aoi,start,end\nA,0,1\nB,5,7\n")
    by_frame = evaluate(_hand_result(), read_annotations(path), frames=True)
    pd.testing.assert_frame_equal(by_frame, table.reset_index())


def test_evaluation_reproduces_the_thesis_figures():
    row = table_row("all", 436, 411, 376, 7780)
    assert round(100 * row["precision"], 2) == 51.48
    assert round(100 * row["recall"], 2) == 53.69
    assert round(100 * row["true_negative_rate"], 2) == 94.98
    assert round(100 * row["balanced_accuracy"], 2) == 74.34
    assert round(100 * row["predicted_positive_rate"], 2) == 9.41


@pytest.mark.parametrize("text, problem", [
    ("aoi,start\nA,1\n", "missing column(s) end"),
    ("aoi,start,end\nA,2,1\n", "end before start in data row 1"),
    ("aoi,start,end\nA,x,1\n", "column 'start' is not numeric in data row 1"),
    ("start,end\n1,2\n", "missing column aoi"),
    ("aoi,start,end\nA,0,0.1\nAA,0,1\n", "unknown AOI(s) 'AA' (data row 2); the mapping's AOIs are A, B"),
])
def test_bad_annotations_give_one_line(tmp_path, capsys, text, problem):
    out = write_result(_hand_result_with_tables(), tmp_path / "o")
    ann = tmp_path / "ann.csv"
    ann.write_text(text)
    assert cli(["evaluate", str(out), "--annotations", str(ann)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(ann) in err and problem in err


def test_annotations_outside_the_mapping_are_warned(tmp_path, capsys):
    out = write_result(_hand_result_with_tables(), tmp_path / "o")
    ann = tmp_path / "ann.csv"
    ann.write_text("aoi,start,end\nA,0,0.15\nB,5,6\n")
    assert cli(["evaluate", str(out), "--annotations", str(ann)]) == 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "warning" in err and "data row 2 (5..6 s)" in err
    assert "outside the mapped section (0..0.9 s)" in err


def _hand_result_with_tables() -> MappingResult:
    r = _hand_result()
    r.per_reference["r"] = pd.DataFrame({"timestamp": r.gaze["timestamp"], "frame": r.gaze["frame"],
                                         "visible": 1, "x": 1.0, "y": 1.0})
    r.run["references"] = ["r"]
    r.scene_gaze = pd.DataFrame({"timestamp": r.gaze["timestamp"], "x": 5.0, "y": 5.0, "confidence": 1.0})
    return r



def test_the_mappings_own_low_confidence_threshold_holds_downstream(tmp_path):
    """A mapping made with ``MapConfig(low_confidence=0.9)``: evaluation, the Eyetrace
    export and fixations take two samples at 0.8 as low confidence, as its statuses do;
    a run record without the setting keeps the default 0.6."""
    ann = tmp_path / "ann.csv"
    ann.write_text("aoi,start,end\nA,0.0,0.15\nB,0.5,0.75\n")
    got = {}
    for threshold in (None, 0.9):
        r = _hand_result_with_tables()
        conf = np.ones(10)
        conf[[1, 5]] = 0.8
        r.gaze["confidence"] = r.scene_gaze["confidence"] = conf
        r.scene_gaze["timestamp"] = np.arange(10) / 100
        r.run["camera"] = THESIS_CAMERA.to_dict()
        if threshold is not None:
            r.run["config"] = {"low_confidence": threshold}
        table = evaluate(r, read_annotations(ann)).set_index("aoi")
        valid = eyetrace_tables(r)["r.tsv"]["field.gaze.valid"].astype(int).tolist()
        got[threshold] = (tuple(table.loc["overall", ["tp", "fp", "fn", "tn"]]), valid,
                          list(analyze(r).fixations["samples"]))
    assert got[None] == ((4, 1, 1, 14), [1] * 10, [10])
    assert got[0.9] == ((2, 1, 3, 14), [1, 0, 1, 1, 1, 0, 1, 1, 1, 1], [8])

# ----------------------------------------------------------------- exports
def test_eyetrace_export_follows_the_journal_layout(tmp_path, mapped):
    result, refs = mapped
    paths = write_eyetrace(result, tmp_path)
    assert sorted(p.name for p in paths) == sorted(
        [f"{r.name}.tsv" for r in refs] + [f"{r.name}__{r.name}.tsv" for r in refs])
    inside = (result.gaze["status"] != "outside_video").to_numpy()
    t0 = result.run["first_frame_time"]
    for r in refs:
        lines = (tmp_path / f"{r.name}.tsv").read_text().splitlines()
        assert all(line.endswith("\t") for line in lines)
        assert lines[0].split("\t")[:-1] == JOURNAL_COLUMNS and len(JOURNAL_COLUMNS) == 33
        assert len(lines) == 1 + inside.sum()
        back = pd.read_csv(tmp_path / f"{r.name}.tsv", sep="\t", usecols=range(33))
        per = result.per_reference[r.name][inside]
        np.testing.assert_allclose(back["field.timestamp"], (per["timestamp"] - t0) * 1000, atol=1e-3)
        np.testing.assert_allclose(back["field.gaze.x"], per["x"], atol=1e-4)
        assert (back["field.width"] == r.size[0]).all() and (back["field.undistorted"] == 1).all()
        roi = pd.read_csv(tmp_path / f"{r.name}__{r.name}.tsv", sep="\t", usecols=range(33))
        np.testing.assert_allclose(roi["field.gaze.x"], (per["x"] + 0.5) / r.size[0], atol=1e-4)
        located = per["x"].notna().to_numpy() & (result.gaze["confidence"][inside] >= 0.6).to_numpy()
        np.testing.assert_array_equal(back["field.gaze.valid"], located.astype(int))
    assert set(eyetrace_tables(result)) == {p.name for p in paths}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_every_table_round_trips(tmp_path, mapped, fmt):
    result, _ = mapped
    analysis = analyze(result)
    tables = result_tables(result, {"fixations": analysis.fixations, "aoi_metrics": analysis.aoi_metrics})
    paths = write_tables(tables, tmp_path, fmt)
    assert len(paths) == len(tables) == 2 + 2 * len(result.references) + 2
    for name, df in tables.items():
        path = tmp_path / f"{name}.{fmt}"
        back = pd.read_parquet(path) if fmt == "parquet" else pd.read_csv(path, keep_default_na=False,
                                                                          na_values=[""])
        assert list(back.columns) == list(df.columns) and len(back) == len(df)
        num = df.select_dtypes("number").columns
        # full precision: a homography's h20, h21 (~1e-4) rounded to 6 decimals moved the
        # corners by pixels
        np.testing.assert_array_equal(back[num].to_numpy(float), df[num].to_numpy(float))


# ----------------------------------------------------------------- heatmaps
def test_density_keeps_the_mass_and_peaks_at_the_point():
    d = density(np.array([[50.0, 40.0]]), np.array([2.0]), (101, 81), sigma=4.0)
    assert d.sum() == pytest.approx(2.0, rel=1e-6)
    assert np.unravel_index(d.argmax(), d.shape) == (40, 50)
    assert d[40, 50] == pytest.approx(2.0 / (2 * np.pi * 16), rel=0.01)
    assert d[40, 54] / d[40, 50] == pytest.approx(np.exp(-0.5), rel=0.02)
    empty = density(np.array([[500.0, 40.0], [np.nan, 1.0]]), np.array([1.0, 1.0]), (101, 81), 4.0)
    assert empty.sum() == 0


def test_sample_density_weighs_samples_by_their_time():
    g = pd.DataFrame({"timestamp": [0.0, 0.1, 0.2, 0.3], "status": ["mapped"] * 3 + ["not_visible"],
                      "reference": ["r", "r", "q", ""], "ref_x": [10.0, 30.0, 10.0, np.nan],
                      "ref_y": [10.0, 10.0, 10.0, np.nan]})
    d = sample_density(g, "r", (40, 20), sigma=1.0)
    assert d.sum() == pytest.approx(0.2, rel=1e-6)
    assert d[10, 10] == pytest.approx(d[10, 30])


def test_heatmap_leaves_unvisited_pixels_gray():
    img = np.random.default_rng(0).integers(0, 255, (40, 60, 3), np.uint8)
    d = np.zeros((40, 60))
    d[20, 30] = 1.0
    out = render_heatmap(img, d)
    gray = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    np.testing.assert_array_equal(out[:10], gray[:10])
    assert not np.array_equal(out[20, 30], gray[20, 30])


# ----------------------------------------------------------------- videos
def test_scene_video_shows_gaze_where_it_was(tmp_path, small, mapped):
    from gazemap import open_recording

    result, refs = mapped
    rec = open_recording(small)
    path = write_scene_video(result, rec, tmp_path / "scene.mp4")
    assert probe(path).frame_count == rec.frame_count
    g = result.gaze
    row = g[(g["status"] == "mapped")].iloc[len(g) // 3]
    frame = int(row["frame"])
    xy = np.round(result.scene_gaze.loc[row.name, ["x", "y"]].to_numpy(float)).astype(int)
    with VideoReader(path) as reader:
        img = reader.read(frame, gray=False)
    patch = img[xy[1] - 1: xy[1] + 2, xy[0] - 1: xy[0] + 2].reshape(-1, 3).mean(axis=0)
    assert np.abs(patch - STATUS_COLOURS["mapped"]).max() < 60


def test_reference_outlines_project_to_raw_pixels_and_a_singular_homography_to_none():
    """The overlay's outline of a reference: through the inverse homography and the lens;
    a singular homography (a degenerate row of a homographies.csv) draws nothing."""
    p = THESIS_CAMERA.undistorted_camera_matrix()
    ref_pts = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]])
    shift = np.array([[1.0, 0, -600], [0, 1, -300], [0, 0, 1]])  # undistorted px -> reference px
    raw = project_to_raw(ref_pts, shift, THESIS_CAMERA, p)
    np.testing.assert_allclose(THESIS_CAMERA.undistorted_from_raw(raw, p), ref_pts + [600, 300], atol=1e-6)
    singular = np.array([[1.0, 0, 30], [0, 0, 0], [0, 0, 1]])
    assert np.isnan(project_to_raw(ref_pts, singular, THESIS_CAMERA, p)).all()


def test_reference_view_shows_the_mapped_gaze(tmp_path, mapped):
    result, refs = mapped
    g = result.gaze
    name = g.loc[g["status"] == "mapped", "reference"].mode().iloc[0]
    path = write_reference_video(result, name, tmp_path / "ref.mp4", trail=1)
    info = probe(path)
    assert info.frame_count == len(result.homographies[name])
    per = result.per_reference[name]
    row = g[(g["status"] == "mapped") & (g["reference"] == name)].iloc[0]
    k = int(np.searchsorted(result.homographies[name]["frame"], row["frame"]))
    xy = np.round(per.loc[row.name, ["x", "y"]].to_numpy(float)).astype(int)
    with VideoReader(path) as reader:
        img = reader.read(k, gray=False)
    patch = img[xy[1] - 1: xy[1] + 2, xy[0] - 1: xy[0] + 2].reshape(-1, 3).mean(axis=0)
    assert np.abs(patch - STATUS_COLOURS["mapped"]).max() < 60
    # the AOIs outlined on the reference, a legend band along the bottom
    aoi = next(a for a in result.aois if a.reference == name)
    edge = np.round(aoi.corners.mean(axis=0) * [1, 0] + [0, aoi.corners[0, 1]]).astype(int)
    edge[1] = max(edge[1], 1)
    line = img[edge[1] - 1: edge[1] + 2, edge[0] - 3: edge[0] + 4].reshape(-1, 3).astype(float)
    assert np.abs(line - AOI_COLOUR).sum(axis=1).min() < 90
    assert img[-3:, :, :].mean() < 80  # the legend's dark band


def test_scanpath_numbers_of_fixations_close_together_do_not_overlap():
    img = np.full((200, 300, 3), 128, np.uint8)
    placed: list[tuple[int, int, int, int]] = []
    for _ in range(3):
        draw_number(img, "12", (150, 100), 10, 0.5, placed)
    for i, a in enumerate(placed):
        for b in placed[i + 1:]:
            assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])


# ----------------------------------------------------------------- CLI and report
@pytest.fixture(scope="module")
def out_dir(tmp_path_factory, mapped):
    out = write_result(mapped[0], tmp_path_factory.mktemp("res") / "out")
    return out


def test_cli_analyze_export_evaluate_report(out_dir, capsys, tmp_path):
    assert cli(["analyze", str(out_dir)]) == 0
    fx = pd.read_csv(out_dir / "fixations.csv")
    m = pd.read_csv(out_dir / "aoi_metrics.csv", keep_default_na=False)
    assert len(fx) > 0 and set(m["aoi"]) == {a.name for a in read_result(out_dir).aois}
    for ref in read_result(out_dir).references:
        for name in ("heatmap_samples.png", "heatmap_fixations.png", "scanpath.png"):
            assert cv2.imread(str(out_dir / ref.name / name)).shape[:2] == ref.image.shape[:2]
    assert cli(["export", str(out_dir)]) == 0
    assert cli(["export", str(out_dir), "--format", "parquet"]) == 0
    assert (out_dir / "export" / "parquet" / "fixations.parquet").is_file()
    g = pd.read_csv(out_dir / "gaze.csv", keep_default_na=False)
    hits = g[g["aoi"] != ""]
    first = hits["aoi"].iloc[0]
    t0 = json.loads((out_dir / "run.json").read_text())["first_frame_time"]
    ann = tmp_path / "ann.csv"
    ann.write_text(f"aoi,start,end\n{first},{hits['timestamp'].iloc[0] - t0},"
                   f"{hits['timestamp'].iloc[-1] - t0}\n")
    capsys.readouterr()
    assert cli(["evaluate", str(out_dir), "--annotations", str(ann), "--json"]) == 0
    rows = {r["aoi"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows[first]["tp"] > 0 and "overall" in rows
    assert cli(["report", str(out_dir)]) == 0
    assert cli(["heatmap", str(out_dir), str(out_dir), "--reference", first, "--out",
                str(tmp_path / "agg.png")]) == 0
    assert cv2.imread(str(tmp_path / "agg.png")) is not None
    assert not list(out_dir.rglob(".*part*"))
    # a mapping without the reference is named and not counted
    other = write_result(_hand_result_with_tables(), tmp_path / "other")
    capsys.readouterr()
    assert cli(["heatmap", str(out_dir), str(other), "--reference", first, "--out",
                str(tmp_path / "agg2.png")]) == 0
    printed = capsys.readouterr()
    assert "1 recording(s)" in printed.out and f"{other}: no reference named {first!r}" in printed.err


def test_commands_on_a_missing_output_folder_give_one_line(tmp_path, capsys):
    for cmd in ("analyze", "report", "export", "video"):
        assert cli([cmd, str(tmp_path / "nope")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "nope" in err


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_opens_in_headless_chromium(out_dir):
    browser_path = _chromium()
    if browser_path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing on CI (make test installs it)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    report = out_dir / "report.html"
    if not report.is_file():
        assert cli(["report", str(out_dir)]) == 0
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=browser_path,
                                     args=["--no-sandbox", "--disable-background-networking"])
        page = browser.new_page()
        page.goto(Path(report).resolve().as_uri())
        for sid in ("summary", "quality", "metrics", "timeline", "heatmaps"):
            assert page.locator(f"section#{sid} h2").count() == 1
        assert page.locator("#metrics table tbody tr").count() == len(read_result(out_dir).aois)
        assert page.locator("#timeline svg rect.run").count() > 0
        widths = page.eval_on_selector_all("#heatmaps img", "els => els.map(e => e.naturalWidth)")
        assert len(widths) == 3 * len(read_result(out_dir).references) and min(widths) > 0
        located = [n for n, h in read_result(out_dir).homographies.items() if (h["status"] != "lost").any()]
        assert page.locator("#quality svg.inliers polyline").count() == len(located) > 0
        browser.close()
