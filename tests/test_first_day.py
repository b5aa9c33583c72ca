"""A researcher's first day: tables of any delimiter, gaze clocks that do not meet the
video's, frame indices, implausible input, Pupil Player exports (issue 38, 3-5, 7, 8)."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

import packagers as pk
from gazemap import open_recording
from gazemap.cli import main as cli
from gazemap.errors import ConsistencyError, FormatError
from gazemap.readers.generic import read_generic
from gazemap.recording import check_clock, describe
from gazemap.video import probe


@pytest.fixture(scope="module")
def native(calm_rec):
    return open_recording(calm_rec)


def _tsv(native, path, clock_s: float = 0.0, unit: float = 1.0, normalized: bool = False,
         frame: bool = False):
    """The native recording's gaze as a tab-separated file, its times in seconds from the
    first frame plus ``clock_s``, divided by ``unit``."""
    g = native.gaze
    t = (g.timestamps - native.frame_times[0] + clock_s) / unit
    xy = g.xy / np.array(native.size) if normalized else g.xy
    df = pd.DataFrame({"ts": t, "gx": xy[:, 0], "gy": xy[:, 1], "q": g.confidence})
    if frame:
        ft = native.frame_times
        df["frame_idx"] = np.abs(g.timestamps[:, None] - ft[None, :]).argmin(axis=1)
    df.to_csv(path, sep="\t", index=False, float_format="%.9f")
    return path


def _same_gaze(a, b, atol=2e-6):
    np.testing.assert_allclose(a.gaze.timestamps - a.frame_times[0], b.gaze.timestamps - b.frame_times[0],
                               atol=atol)
    ok = np.isfinite(a.gaze.xy).all(axis=1)
    np.testing.assert_allclose(a.gaze.xy[ok], b.gaze.xy[ok], atol=1e-6)


def test_a_tab_separated_gaze_file_is_read_and_its_delimiter_named(native, tmp_path, capsys):
    gaze = _tsv(native, tmp_path / "gaze.tsv")
    rec = read_generic(gaze, native.video_path, None, {"time": "ts", "x": "gx", "y": "gy", "confidence": "q"})
    _same_gaze(native, rec)
    assert describe(rec)[0]["gaze_file"] == f"{gaze} (tab-separated)"
    with pytest.raises(FormatError, match=r"missing column\(s\) nope \(found tab-separated columns: ts, gx"):
        read_generic(gaze, native.video_path, None, {"time": "nope", "x": "gx", "y": "gy"})
    semi = tmp_path / "gaze.csv"
    semi.write_text(gaze.read_text().replace("\t", ";"))
    _same_gaze(native, read_generic(semi, native.video_path, None, {"time": "ts", "x": "gx", "y": "gy"}))


def test_a_gaze_clock_that_never_meets_the_video_stops_map_before_any_work(native, tmp_path, capsys):
    gaze = _tsv(native, tmp_path / "gaze.tsv", clock_s=92.458)
    args = ["--gaze", str(gaze), "--video", str(native.video_path), "--columns", "time=ts,x=gx,y=gy"]
    ref = sorted((native.video_path.parent / "references").glob("*.png"))[0]
    out = tmp_path / "out"
    assert cli(["map", *args, "--reference", str(ref), "--out", str(out), "--no-cache"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(gaze) in err and "0% of gaze samples fall within the video" in err
    suggested = float(re.search(r"--offset (-?[\d.]+) would line up", err).group(1))
    assert abs(suggested + 92.458) < 1 / 30  # the starts lined up: within a frame of the truth
    assert "mapping [" not in err and not out.exists()
    assert cli(["info", *args]) == 0
    assert f"--offset {suggested:.3f}" in capsys.readouterr().out
    # with the suggested offset the clocks meet and the gaze is the native one
    rec = read_generic(gaze, native.video_path, None, {"time": "ts", "x": "gx", "y": "gy"}, offset=-92.458)
    check_clock(rec)
    _same_gaze(native, rec)


def test_half_the_gaze_past_the_video_is_taken_where_it_covers_the_video(native, tmp_path):
    """A Neon recording whose later parts' videos are missing has most gaze past the video."""
    t = native.gaze.timestamps - native.frame_times[0]
    longer = np.r_[t, t[-1] + np.arange(1, 3 * len(t)) / 120]
    rec = read_generic(_tsv(native, tmp_path / "g.tsv"), native.video_path, None,
                       {"time": "ts", "x": "gx", "y": "gy"})
    from gazemap.recording import Gaze, Recording

    n = len(longer)
    rec2 = Recording(rec.video_path, rec.frame_times, Gaze(longer, np.full((n, 2), 10.0), np.ones(n)),
                     rec.camera, rec.metadata)
    check_clock(rec2)  # no error
    early = Recording(rec.video_path, rec.frame_times,
                      Gaze(longer - longer[-1] - 5, np.full((n, 2), 10.0), np.ones(n)), rec.camera,
                      rec.metadata)
    with pytest.raises(ConsistencyError, match="another clock"):
        check_clock(early)


def test_gaze_is_aligned_by_its_frame_index(native, tmp_path):
    gaze = _tsv(native, tmp_path / "gaze.tsv", clock_s=5000.0, frame=True)
    cols = {"time": "ts", "x": "gx", "y": "gy", "frame": "frame_idx"}
    rec = read_generic(gaze, native.video_path, None, cols)  # no offset given
    # the shift is the median of (frame time - sample time): within half a frame of exact
    err = (rec.gaze.timestamps - rec.frame_times[0]) - (native.gaze.timestamps - native.frame_times[0])
    assert np.ptp(err) < 1e-6 and abs(err[0]) < 0.5 / 30
    only = read_generic(gaze, native.video_path, None, {"x": "gx", "y": "gy", "frame": "frame_idx"})
    nearest = np.abs(only.gaze.timestamps[:, None] - only.frame_times[None, :]).argmin(axis=1)
    np.testing.assert_array_equal(nearest, pd.read_csv(gaze, sep="\t")["frame_idx"])
    df = pd.read_csv(gaze, sep="\t")
    df["frame_idx"] += 1910
    df.to_csv(gaze, sep="\t", index=False)
    with pytest.raises(ConsistencyError, match=r"frame index 1910\.\.\d+ in column 'frame_idx' does not fit"):
        read_generic(gaze, native.video_path, None, cols)


def test_implausible_rate_and_spread_are_warned(native, tmp_path, capsys):
    cols = {"time": "ts", "x": "gx", "y": "gy"}
    seconds, millis = _tsv(native, tmp_path / "s.tsv"), _tsv(native, tmp_path / "ms.tsv", unit=1e-3)
    for path, unit, rate in ((seconds, "ms", "1.2e+05 Hz"), (millis, "s", "0.12 Hz")):
        problems = {p.kind: p.message for p in describe(read_generic(path, native.video_path, None, cols,
                                                                     unit))[1]}
        assert rate in problems["gaze_rate"] and "--time-unit" in problems["gaze_rate"], unit
    # normalized coordinates read as pixels
    gaze = _tsv(native, tmp_path / "norm.tsv", normalized=True)
    rec = read_generic(gaze, native.video_path, None, {"time": "ts", "x": "gx", "y": "gy"})
    problems = {p.kind: p.message for p in describe(rec)[1]}
    assert "--coords normalized" in problems["gaze_spread"] and "gaze_rate" not in problems
    assert not {"gaze_rate", "gaze_spread"} & {p.kind for p in describe(native)[1]}


def _posthoc(native, root):
    """A Pupil Capture recording whose gaze is only in Player exports: 000 with gaze
    flagged unreliable, 002 the real one; neither holds the world video."""
    rec = pk.pupil_recording(native, root / "rec")
    (rec / "gaze.pldata").unlink()
    good = pk.pupil_export(native, root / "tmp_export")
    for name, conf in (("000", 0.1), ("002", None)):
        folder = rec / "exports" / name
        folder.mkdir(parents=True)
        df = pd.read_csv(good / "gaze_positions.csv")
        if conf is not None:
            df["confidence"] = conf
        df.to_csv(folder / "gaze_positions.csv", index=False, float_format="%.12g")
    shutil.rmtree(root / "tmp_export")
    return rec


def test_pupil_core_gaze_only_in_player_exports(native, tmp_path):
    rec_dir = _posthoc(native, tmp_path)
    rec = open_recording(rec_dir)
    assert rec.metadata["format"] == "pupil_core"
    assert rec.metadata["gaze_path"] == str(rec_dir / "exports" / "002" / "gaze_positions.csv")
    assert any("export 002 (the newest of 2" in w for w in rec.metadata["warnings"])
    _same_gaze(native, rec, atol=1e-5)
    old = open_recording(rec_dir / "exports" / "000")  # the export named, its video from above
    assert old.video_path == rec_dir / "world.mp4" and (old.gaze.confidence == 0.1).all()
    np.testing.assert_allclose(old.frame_times, rec.frame_times)


def test_the_generic_route_is_read_again_by_later_commands(native, tmp_path, capsys):
    gaze = _tsv(native, tmp_path / "gaze.tsv", clock_s=-3.0, unit=1e-3)  # ms on its own clock
    ref = sorted((native.video_path.parent / "references").glob("*.png"))[0]
    out = tmp_path / "out"
    args = ["--gaze", str(gaze), "--video", str(native.video_path), "--columns",
            "time=ts,x=gx,y=gy,confidence=q", "--time-unit", "ms", "--offset", "3"]
    assert cli(["map", *args, "--reference", str(ref), "--out", str(out),
                "--cache-dir", str(tmp_path / "c")]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["generic"] == {"gaze": str(gaze), "video": str(native.video_path), "camera": None,
                              "columns": {"time": "ts", "x": "gx", "y": "gy", "confidence": "q"},
                              "time_unit": "ms", "coords": "px", "origin": "top", "offset": 3.0}
    assert cli(["video", str(out), "--kind", "scene"]) == 0
    assert probe(out / "scene_video.mp4").frame_count == native.frame_count


def test_aois_in_raw_frame_pixels_are_refused_with_reference_images(calm_rec, tmp_path, capsys):
    ref = sorted((calm_rec / "references").glob("*.png"))[0]
    aois = tmp_path / "rois.json"
    aois.write_text(json.dumps({"space": "raw", "aois": [
        {"name": "a", "reference": ref.stem, "corners": [[0, 0], [9, 0], [9, 9], [0, 9]]}]}))
    assert cli(["map", str(calm_rec), "--reference", str(ref), "--aois", str(aois), "--out",
                str(tmp_path / "o"), "--no-cache"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(aois) in err and "--keyframe" in err


@pytest.fixture(scope="module")
def screen(tmp_path_factory):
    """The real Pupil Invisible recording, whose wearer watches a monitor playing a video,
    and the monitor cut from its first frame as the reference."""
    import cv2

    from conftest import SHARED_DATA
    from gazemap.video import VideoReader

    folder = SHARED_DATA / "pupil_player_export_invisible"
    if not folder.is_dir():
        pytest.skip(f"the real recordings are not here ({SHARED_DATA})")
    with VideoReader(folder / "world.mp4") as r:
        frame = next(r.frames(0, 1, gray=False))[1]
    ref = tmp_path_factory.mktemp("screen") / "monitor.png"
    cv2.imwrite(str(ref), frame[140:710, 200:1070])
    return folder, ref


def test_a_screen_playing_a_video_is_noted_as_changing_content(screen, tmp_path, capsys):
    folder, ref = screen
    out, cache = tmp_path / "o", tmp_path / "c"
    args = ["map", str(folder), "--reference", str(ref), "--out", str(out), "--cache-dir", str(cache)]
    assert cli(args) == 0
    err = capsys.readouterr().err
    assert "AOI 'monitor'" in err and "--occlusion off" in err
    assert (pd.read_csv(out / "gaze.csv")["status"] == "occluded").mean() > 0.25
    assert cli([*args, "--occlusion", "off"]) == 0
    printed = capsys.readouterr()
    assert "occluded 0.0%" in printed.out and "AOI 'monitor'" not in printed.err
    assert (pd.read_csv(out / "gaze.csv")["status"] == "mapped").all()
    assert json.loads((out / "run.json").read_text())["chunks_from_cache"] == 2  # both halves cached


def test_a_dynamic_aoi_is_never_occluded(screen, tmp_path):
    from gazemap.mapping import AOI, map_recording
    from gazemap.references import load_reference

    folder, ref = screen
    rec, monitor = open_recording(folder), load_reference(ref)
    cache = tmp_path / "c"
    w, h = monitor.size
    screen_aoi = [[60, 30], [w - 60, 30], [w - 60, h - 80], [60, h - 80]]  # the picture, not the bezel
    auto = map_recording(rec, [monitor], [AOI("picture", "monitor", screen_aoi)], cache_dir=cache)
    dyn = map_recording(rec, [monitor], [AOI("picture", "monitor", screen_aoi, dynamic=True)],
                        cache_dir=cache)
    hidden = auto.gaze["status"] == "occluded"
    assert hidden.sum() > 10 and dyn.run["chunks_from_cache"] == 2
    inside = AOI.inside(AOI("p", "monitor", screen_aoi).coords(auto.gaze[["ref_x", "ref_y"]].to_numpy()))
    assert (dyn.gaze.loc[inside, "status"] != "occluded").all()
    np.testing.assert_array_equal(dyn.gaze.loc[~inside, "status"], auto.gaze.loc[~inside, "status"])
