"""How fast the workbench answers frame requests: stepping one frame on, playing, and
jumping to random frames, over loopback from a running server, at the recording's size.

    python bench/bench_frames.py [--clips calm:fisheye calm:neon] [--requests 150] [--out bench_out/frames]

Each clip (``scene:lens``, see bench_sizes.py) is rendered once into ``--out``; a clip
may also be a recording folder of any format.  Prints
the median and 95th percentile of the answer times in a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import threading
import time
import urllib.request
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine  # noqa: E402

import gazemap.ui.proxy as proxy  # noqa: E402
from gazemap.synth import SynthOptions, synthesize  # noqa: E402
from gazemap.ui.server import serve  # noqa: E402


def _server(folders: list[Path]) -> tuple[str, object]:
    held: dict = {}
    ready = threading.Event()

    def on_ready(address, server):
        held.update(address=address, server=server)
        ready.set()

    threading.Thread(target=serve, args=(folders, 0, False, "bench", on_ready), daemon=True).start()
    ready.wait(30)
    while not held["server"].started:
        time.sleep(0.05)
    return held["address"].split("/?")[0], held["server"]


def _get(url: str, data: bytes | None = None) -> float:
    t = time.perf_counter()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"} if data else {})
    with urllib.request.urlopen(req, timeout=60) as r:
        r.read()
    return (time.perf_counter() - t) * 1000


def _measure(clip: str, source: str, args: argparse.Namespace) -> list[tuple]:
    project = args.out.resolve() / "project" / Path(clip).name.replace(":", "_")
    shutil.rmtree(project, ignore_errors=True)
    project.mkdir(parents=True)
    if Path(clip).is_dir():  # a recording of any format, left where it is (read only)
        name = str(Path(clip).resolve())
    else:
        scene, lens = clip.split(":")
        name = str(args.out.resolve() / clip.replace(":", "_") / "rec")
        if not Path(name).exists():
            synthesize(Path(name), SynthOptions(scene=scene, seconds=10.0, seed=1, lens=lens))
    base, server = _server([project, Path(name)])
    tok = "token=bench"
    _get(f"{base}/api/recordings?{tok}", json.dumps({"path": name}).encode())
    t = time.perf_counter()
    while True:  # the copy is made in the background when the recording is first opened
        with urllib.request.urlopen(f"{base}/api/recordings/r1/info?{tok}") as r:
            info = json.loads(r.read())
        if info["scrubbing_copy"]["state"] != "building":
            break
        time.sleep(0.1)
    copy = info["scrubbing_copy"]["state"]
    made = time.perf_counter() - t
    if copy == "ready":
        size = sum(p.stat().st_size for p in (project / proxy.FOLDER).glob("*.mp4")) / 1e6
        print(f"{Path(clip).name}: scrubbing copy made in {made:.1f} s, {size:.1f} MB")
    frames = info["frame_count"]
    url = f"{base}/api/recordings/r1/frames"
    stepped = min(args.requests, frames // 2)
    step = [_get(f"{url}/{k}.jpg?{tok}") for k in range(stepped)]
    rng = random.Random(0)
    unseen = rng.sample(range(stepped, frames), min(50, frames - stepped))  # not kept yet
    jumps = [_get(f"{url}/{k}.jpg?{tok}") for k in unseen]
    server.should_exit = True  # type: ignore[attr-defined]
    shown = source if copy == "ready" or source == "original" else f"original ({copy})"
    return [(Path(clip).name, f"{info['width']}x{info['height']}", shown, label, float(np.median(ms)),
             float(np.percentile(ms, 95)))
            for label, ms in (("step one frame on", step[1:]), ("jump to a random frame", jumps))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", nargs="+", default=["calm:fisheye", "calm:neon"])
    ap.add_argument("--requests", type=int, default=150, help="frames stepped through (at most 250)")
    ap.add_argument("--out", type=Path, default=Path("bench_out/frames"))
    args = ap.parse_args()
    rows = []
    for clip in args.clips:
        for source in ("original", "scrubbing copy"):
            # the original's row: no copy is made (every group of pictures counts as short)
            proxy.NEEDED_ABOVE = 10**9 if source == "original" else 2 * proxy.GOP
            rows += _measure(clip, source, args)
    print(f"{machine()}, {date.today()}\n")
    print("| clip | size | frames from | request | median ms | p95 ms |\n|---|---|---|---|---|---|")
    for clip, size, source, label, med, p95 in rows:
        print(f"| {clip} | {size} | {source} | {label} | {med:.1f} | {p95:.1f} |")


if __name__ == "__main__":
    main()
