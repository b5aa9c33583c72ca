"""``gazemap batch`` on real Dask processes: results, resuming after a kill, a separate
scheduler and workers, reruns that redo only what changed, and a bad recording."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from gazemap import open_recording
from gazemap.mapping import MapConfig, map_recording, write_result
from gazemap.references import load_reference
from gazemap.tracking.config import TrackerConfig

ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _batch(study: Path, out: Path, *extra: str, wait: bool = True, timeout: float = 180):
    cmd = [sys.executable, "-m", "gazemap.cli", "batch", str(study), "--out", str(out), *extra]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ENV)


def _tree(out: Path) -> dict[str, bytes]:
    """Every output file's bytes, the bookkeeping folder (timings, cache) aside."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and ".batch" not in p.relative_to(out).parts}


def _manifests(out: Path) -> dict[str, float]:
    folder = out / ".batch" / "tasks"
    return {p.name: p.stat().st_mtime_ns for p in folder.glob("*.json")} if folder.is_dir() else {}


def _wait_for(cond, timeout: float = 120) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            pytest.fail("timed out")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def study(render, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    for seed in (5, 6):
        rec = render("calm", seconds=3.0, size=(640, 360), seed=seed)
        shutil.copytree(rec, root / "rec" / f"p{seed}")
    path = root / "study.toml"
    path.write_text('recordings = ["rec/*"]\nreferences = ["rec/p5/references/[ci][om][fm]*.png"]\n'
                    'exports = ["csv"]\ntask_frames = 30\n[tracker]\nchunk_frames = 30\n')
    return path


@pytest.fixture(scope="module")
def reference_run(study) -> Path:
    out = study.parent / "out_ref"
    done = _batch(study, out, "--workers", "2")
    assert done.returncode == 0, done.stderr
    assert "2 recordings, 2 mapped, 0 failed" in done.stdout
    return out


def test_study_outputs(study, reference_run):
    out = reference_run
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["recordings"], summary["mapped"], summary["failed"]) == (2, 2, 0)
    assert summary["minutes_of_video"] == pytest.approx(2 * 89 / 30 / 60, abs=1e-5)
    import pandas as pd

    metrics = pd.read_csv(out / "aoi_metrics.csv")
    for name in ("p5", "p6"):
        own = pd.read_csv(out / name / "aoi_metrics.csv")
        mine = metrics[metrics["recording"] == name].drop(columns="recording").reset_index(drop=True)
        pd.testing.assert_frame_equal(mine, own)
        gaze = pd.read_csv(out / name / "gaze.csv")
        inside = gaze[gaze["status"] != "outside_video"]
        share = (inside["status"] == "mapped").mean()  # of the samples within the video
        assert summary["share_mapped"][name] == pytest.approx(share, abs=1e-6) and share > 0.5
        assert (out / name / "export" / "csv" / "gaze.csv").is_file()
        assert (out / name / "report.html").is_file()
    assert sorted(p.stem for p in (out / "heatmaps").glob("*.png")) == ["coffee", "immunohistochemistry"]


def test_batch_maps_as_the_library_does(study, reference_run, tmp_path):
    """A recording's mapping in a batch, registered in tasks of one chunk each on two
    workers, is the mapping of one job with the same settings, byte for byte."""
    rec = open_recording(study.parent / "rec" / "p6")
    folder = study.parent / "rec" / "p5" / "references"
    refs = [load_reference(folder / f"{n}.png") for n in ("coffee", "immunohistochemistry")]
    result = map_recording(rec, refs, config=MapConfig(tracker=TrackerConfig(chunk_frames=30), workers=1))
    write_result(result, tmp_path / "one")
    for name in ("gaze.csv", "aoi_hits.csv", "immunohistochemistry/homographies.csv", "coffee/gaze.csv"):
        assert (tmp_path / "one" / name).read_bytes() == (reference_run / "p6" / name).read_bytes(), name


def test_nothing_runs_again(study, reference_run):
    done = _batch(study, reference_run, "--dry-run")
    assert done.returncode == 0
    assert done.stdout.strip().splitlines()[-1] == "0 of 11 tasks would run, 11 are done"


def test_driver_killed_then_resumed(study, reference_run, tmp_path):
    out = tmp_path / "out"
    proc = _batch(study, out, "--workers", "2", wait=False)
    _wait_for(lambda: len(_manifests(out)) >= 2)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    before = _manifests(out)
    assert 2 <= len(before) < 11
    done = _batch(study, out, "--workers", "2")
    assert done.returncode == 0, done.stderr
    ran = json.loads((out / ".batch" / "last_run.json").read_text())["ran"]
    assert len(ran) == 11 - len(before)
    after = _manifests(out)
    assert all(after[name] == mtime for name, mtime in before.items())  # finished tasks not redone
    assert _tree(out) == _tree(reference_run)


def test_worker_killed_then_done(study, reference_run, tmp_path):
    out = tmp_path / "out"
    proc = _batch(study, out, "--workers", "2", wait=False)
    _wait_for(lambda: len(_manifests(out)) >= 1)
    workers = [c for c in psutil.Process(proc.pid).children() if "spawn_main" in " ".join(c.cmdline())]
    assert len(workers) == 2
    workers[0].send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err.decode()
    assert _tree(out) == _tree(reference_run)
    again = _batch(study, out, "--dry-run")
    assert again.stdout.strip().splitlines()[-1] == "0 of 11 tasks would run, 11 are done"


def test_separate_scheduler_and_workers(study, reference_run, tmp_path):
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(file)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(file.is_file, 60)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(file),
                 "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"], env=ENV,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        done = _batch(study, tmp_path / "out", "--scheduler", address)
        assert done.returncode == 0, done.stderr
        assert _tree(tmp_path / "out") == _tree(reference_run)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(30)


def test_other_aois_redo_no_registration(study, reference_run, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference_run, out)
    aois = study.parent / "aois.json"
    aois.write_text(json.dumps({"aois": [{"name": "face", "reference": "coffee",
                                          "corners": [[100, 50], [400, 50], [400, 350], [100, 350]]}]}))
    changed = study.parent / "study_aois.toml"
    changed.write_text(study.read_text().replace("exports =", 'aois = "aois.json"\nexports ='))
    dry = _batch(changed, out, "--dry-run").stdout.strip().splitlines()
    assert all(line.startswith("done  register/") for line in dry if "register/" in line)
    assert sum("register/" in line for line in dry) == 6
    for name in ("map/p5", "map/p6"):
        assert f"run   {name}  (aois changed)" in dry
    assert "run   study  (recordings changed)" in dry
    done = _batch(changed, out, "--workers", "1")
    assert done.returncode == 0, done.stderr
    ran = json.loads((out / ".batch" / "last_run.json").read_text())["ran"]
    assert sorted(ran) == ["analyze/p5", "analyze/p6", "map/p5", "map/p6", "study"]
    import pandas as pd

    metrics = pd.read_csv(out / "aoi_metrics.csv")
    assert sorted(metrics["aoi"]) == ["face", "face"]


def test_bad_recording_fails_alone(study, reference_run, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(reference_run, out)
    broken = study.parent / "rec" / "p7"
    shutil.copytree(study.parent / "rec" / "p5", broken)
    try:
        camera = json.loads((broken / "camera.json").read_text())
        camera["width"], camera["height"] = 1920, 1080
        (broken / "camera.json").write_text(json.dumps(camera))
        done = _batch(study, out, "--workers", "1")
    finally:
        shutil.rmtree(broken)
    assert done.returncode == 1
    assert "3 recordings, 2 mapped, 1 failed" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["failures"]) == ["p7"] and "camera.json" in summary["failures"]["p7"]
    assert "\n" not in summary["failures"]["p7"] and "Traceback" not in done.stderr
    assert summary["mapped"] == 2 and not (out / "p7").exists()


def test_study_report_in_chromium(reference_run):
    browser_path = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser_path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing on CI (make test installs it)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=browser_path,
                                     args=["--no-sandbox", "--disable-background-networking"])
        page = browser.new_page()
        page.goto((reference_run / "report.html").resolve().as_uri())
        assert page.locator("#recordings tbody tr").count() == 2
        assert page.locator("#metrics tbody tr").count() == 4  # two whole-picture AOIs each
        widths = page.eval_on_selector_all("#heatmaps img", "els => els.map(e => e.naturalWidth)")
        assert len(widths) == 2 and min(widths) > 0
        page.click("#recordings a >> text=p6")
        assert page.url.endswith("/p6/report.html")
        assert page.locator("section#summary h2").count() == 1
        browser.close()


def test_keyframe_recording_by_the_chain_method(study, tmp_path):
    """A recording mapped onto a keyframe by the thesis's method in a batch is what
    ``gazemap map --method chain`` gives."""
    path = study.parent / "study_chain.toml"
    path.write_text('recordings = ["rec/p5"]\n[recording.p5]\nkeyframe = 20\nmethod = "chain"\n'
                    'end = 1.2\n')
    done = _batch(path, tmp_path / "out", "--workers", "1")
    assert done.returncode == 0, done.stderr
    rec = study.parent / "rec" / "p5"
    one = subprocess.run([sys.executable, "-m", "gazemap.cli", "map", str(rec), "--method", "chain",
                          "--keyframe", "20", "--end", "1.2", "--out", str(tmp_path / "one"), "--no-cache"],
                         capture_output=True, text=True, env=ENV)
    assert one.returncode == 0, one.stderr
    for name in ("gaze.csv", "keyframe_20/homographies.csv", "keyframe_20/reference.png"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "out" / "p5" / name).read_bytes(), name
