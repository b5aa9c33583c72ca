"""Make the workbench screenshots in README.md (docs/img/workbench*.png), so they show
the page as it is: renders a calm gallery recording, opens it in the workbench in
headless Chromium, adds a painting as the reference, draws an AOI, maps, and steps to a
fixation.

    python docs/screenshots.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import threading
from pathlib import Path

from gazemap.synth import SynthOptions, synthesize
from gazemap.ui.server import serve


def _start(folder: Path) -> tuple[str, object]:
    held: dict = {}
    ready = threading.Event()
    threading.Thread(target=serve, args=([folder], 0, False, "shots", lambda a, s: (held.update(a=a, s=s),
                                                                                     ready.set())),
                     daemon=True).start()
    ready.wait(30)
    while not held["s"].started:
        threading.Event().wait(0.05)
    return held["a"], held["s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "img")
    args = ap.parse_args()
    from playwright.sync_api import expect, sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        project = Path(tmp) / "study"
        synthesize(project / "p01", SynthOptions(scene="calm", seconds=6.0, seed=3))
        address, server = _start(project)
        import pandas as pd

        truth = pd.read_csv(project / "p01" / "truth" / "gaze.csv", keep_default_na=False)
        painting = truth.loc[truth["aoi"] != "", "aoi"].mode().iloc[0]  # the one looked at most
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1560, "height": 1120})
            page.goto(address)
            page.wait_for_selector("body[data-ready='1']")
            page.fill("#add-path", str(project / "p01"))
            page.click("#add-button")
            expect(page.locator("#recordings li")).to_have_count(1)
            page.fill("#add-ref-path", str(project / "p01" / "references" / f"{painting}.png"))
            page.click("#add-ref")
            expect(page.locator("#refs")).to_have_value(painting)
            page.wait_for_timeout(400)
            page.click("#new-aoi")
            page.fill("#aoi-name", "centre")
            for x, y in ((150, 120), (380, 120), (380, 300), (150, 300)):
                page.locator("#ref-canvas").click(position={"x": x, "y": y})
            expect(page.locator("#aoi-list li")).to_have_count(1)
            page.click("#run")
            expect(page.locator("#progress-text")).to_have_attribute("data-state", "done", timeout=300_000)
            page.click("#fix-next")
            for _ in range(12):
                if painting in page.locator("#fix-text").inner_text():
                    break
                page.click("#fix-next")
            page.wait_for_timeout(800)
            args.out.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out / "workbench.png"))
            page.locator("#reference").screenshot(path=str(args.out / "workbench_reference.png"))
            browser.close()
        server.should_exit = True  # type: ignore[attr-defined]
    print(f"wrote {args.out / 'workbench.png'} and {args.out / 'workbench_reference.png'}")


if __name__ == "__main__":
    main()
