"""The workbench page in headless Chromium: the whole workflow, as a user clicks it."""

from __future__ import annotations

import json
import os
import shutil
import urllib.error
import urllib.request
from contextlib import contextmanager

import pytest

from .conftest import start


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing on CI (make test installs it)")
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    return path


@contextmanager
def _workbench_page(project):
    """The workbench served on ``project`` and its page open in headless Chromium, ready:
    (its address, the page, the page's errors)."""
    from playwright.sync_api import sync_playwright

    browser_path = _chromium()
    base, server, thread = start([project], "page-token")
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=browser_path,
                                         args=["--no-sandbox", "--disable-background-networking"])
            page = browser.new_page(viewport={"width": 1500, "height": 1100})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{base}/?token=page-token")
            page.wait_for_selector("body[data-ready='1']")
            yield base, page, errors
            browser.close()
    finally:
        server.should_exit = True
        thread.join(30)


def _metric(page, aoi: str, column: int) -> float:
    return float(page.locator(f"#metrics tbody tr[data-aoi='{aoi}'] td").nth(column).inner_text())


def test_the_whole_workflow_in_the_page(project):
    from playwright.sync_api import expect

    with _workbench_page(project) as (base, page, errors):
        # open a recording
        page.fill("#add-path", str(project / "rec"))
        page.click("#add-button")
        expect(page.locator("#recordings li")).to_have_text(["rec"])
        expect(page.locator("#frame-img")).to_have_attribute("data-frame", "0")
        # scrub: slider, arrow keys, shift for a second
        page.locator("#slider").fill("30")
        expect(page.locator("#frame-img")).to_have_attribute("data-frame", "30")
        page.locator("body").click(position={"x": 5, "y": 5})
        page.keyboard.press("ArrowRight")
        expect(page.locator("#frame-img")).to_have_attribute("data-frame", "31")
        page.keyboard.press("Shift+ArrowLeft")
        expect(page.locator("#frame-img")).to_have_attribute("data-frame", "1")
        page.locator("#slider").fill("40")
        expect(page.locator("#frame-img")).to_have_attribute("data-frame", "40")
        # the frame on screen as the keyframe
        page.click("#take-keyframe")
        expect(page.locator("#refs")).to_have_value("keyframe_40")
        page.wait_for_function("document.getElementById('ref-canvas') && "
                               "document.querySelector('#refs').value === 'keyframe_40'")
        page.wait_for_timeout(300)
        # an AOI by four clicks: the painting the viewer looks at, in the keyframe
        page.click("#new-aoi")
        page.fill("#aoi-name", "painting")
        canvas = page.locator("#ref-canvas")
        for x, y in ((200, 150), (330, 150), (330, 260), (200, 260)):
            canvas.click(position={"x": x, "y": y})
        expect(page.locator("#aoi-list li")).to_have_count(1)
        # run: progress to the end
        page.click("#run")
        expect(page.locator("#progress-text")).to_have_attribute("data-state", "done", timeout=120_000)
        assert page.eval_on_selector("#progress", "p => p.value === p.max && p.max > 1")
        expect(page.locator("#metrics tbody tr[data-aoi='painting']")).to_have_count(1)
        dwell = _metric(page, "painting", 2)
        page.wait_for_function("document.getElementById('heatmap').naturalWidth > 0")
        # correct one fixation: off the reference
        page.click("#fix-next")
        expect(page.locator("#fix-text")).to_contain_text("fixation 1/")
        page.click("#fix-off")
        expect(page.locator("#fix-text")).to_have_attribute("data-corrected", "1")
        cell = "#metrics tbody tr[data-aoi='painting'] td:nth-child(3)"
        page.wait_for_function(f"parseFloat(document.querySelector(\"{cell}\").textContent) < {dwell}")
        assert _metric(page, "painting", 2) < dwell
        page.screenshot(path=str(project / "workbench.png"))
        # reload: everything as it was left
        page.reload()
        page.wait_for_selector("body[data-ready='1']")
        expect(page.locator("#recordings li.current")).to_have_text("rec")
        expect(page.locator("#refs")).to_have_value("keyframe_40")
        expect(page.locator("#aoi-list li")).to_have_count(1)
        expect(page.locator("#metrics tbody tr[data-aoi='painting']")).to_have_count(1)
        assert _metric(page, "painting", 2) < dwell
        assert not errors, errors
        saved = json.loads((project / "gazemap_project.json").read_text())
        assert saved["recordings"][0]["aois"]["keyframe_40"][0]["name"] == "painting"
        corrections = json.loads((project / "outputs" / "rec" / "corrections.json").read_text())
        assert len(corrections["corrections"]) == 1
        for url in (f"{base}/api/project", f"{base}/api/browse?path=../..&token=page-token"):
            with pytest.raises(urllib.error.HTTPError) as info:
                urllib.request.urlopen(url, timeout=10)
            assert info.value.code == 403
            info.value.close()


_DOT_AT_GAZE = """async () => {
  const frame = +document.getElementById('frame-img').dataset.frame;
  const rid = document.querySelector('#recordings li.current').dataset.rid;
  const gaze = await (await fetch(`/api/recordings/${rid}/gaze?first=${frame}&stop=${frame + 1}`)).json();
  const ctx = document.getElementById('overlay').getContext('2d');
  return gaze.map((g) => Array.from(ctx.getImageData(Math.round(g.x), Math.round(g.y), 1, 1).data));
}"""


def test_a_gaze_table_is_lined_up_with_its_video_in_the_page(project, small):
    from playwright.sync_api import expect

    from .conftest import table_on_its_own_clock

    native, _ = table_on_its_own_clock(project, small, 92.458)
    with _workbench_page(project) as (base, page, errors):
        page.click("#table-form summary")
        page.fill("#table-gaze", "table/p01_gaze.tsv")
        page.fill("#table-video", "table/world.mp4")
        page.fill("#table-camera", "rec/camera.json")
        page.fill("#table-columns", "time=t,x=gx,y=gy,confidence=q")
        page.select_option("#table-unit", "ms")
        page.click("#table-add")
        expect(page.locator("#recordings li")).to_have_text(["p01_gaze"])
        expect(page.locator("#clock-box")).to_be_visible()
        expect(page.locator("#problems")).to_contain_text("another clock")
        expect(page.locator("#frame-status")).to_have_text("no reference located; gaze: ")
        # the suggestion lines up the starts: gaze on the frames, the problem gone
        suggested = -92.458 - float(native.gaze.timestamps[0] - native.frame_times[0])
        expect(page.locator("#offset-suggested")).to_contain_text(f"{suggested:.3f} s")
        page.click("#offset-suggested")
        expect(page.locator("#offset")).to_have_value(str(round(suggested, 6)))
        expect(page.locator("#problems")).not_to_contain_text("another clock")
        expect(page.locator("#frame-status")).to_contain_text("gaze: unmapped")
        dots = page.evaluate(_DOT_AT_GAZE)
        assert dots and all(d[3] > 200 and d[0] > 200 and d[1] < 60 for d in dots), dots  # drawn there
        # nudged by one frame, then typed: the project keeps it over a reload
        page.click("#offset-frame-on")
        expect(page.locator("#message")).to_contain_text("gaze clock offset -92.429 s")
        nudged = float(page.input_value("#offset"))
        assert nudged == pytest.approx(suggested + 1 / native.frame_rate, abs=5e-6)  # to the microsecond
        puts: list[str] = []
        page.on("request", lambda r: r.method == "PUT" and "/settings" in r.url and puts.append(r.url))
        page.fill("#offset", "-92.458")
        page.click("#offset-set")  # the box's change fires first: the offset is sent once
        expect(page.locator("#message")).to_have_text("gaze clock offset -92.458 s")
        assert len(puts) == 1, puts
        # mapped at it; a later nudge says the mapping shown was made at the other offset
        page.fill("#add-ref-path", "rec/references/coffee.png")
        page.click("#add-ref")
        expect(page.locator("#refs")).to_have_value("coffee")
        page.click("#run")
        expect(page.locator("#progress-text")).to_have_attribute("data-state", "done", timeout=120_000)
        expect(page.locator("#status-counts")).not_to_contain_text("run again")
        page.click("#offset-ms-on")
        expect(page.locator("#status-counts")).to_contain_text(
            "mapped with the gaze clock offset -92.458 s, now -92.448 s: run again")
        expect(page.locator("#frame-status")).to_contain_text("gaze: unmapped")
        page.fill("#offset", "-92.458")
        page.click("#offset-set")
        expect(page.locator("#status-counts")).not_to_contain_text("run again")
        page.reload()
        page.wait_for_selector("body[data-ready='1']")
        expect(page.locator("#offset")).to_have_value("-92.458")
        assert errors == []
