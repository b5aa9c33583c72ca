"""A study by ``gazemap batch`` beside the same recordings mapped one after another by
``gazemap map`` + ``analyze`` + ``report`` (what a user does without it), in one run;
then the batch run again (nothing to do), with other AOIs (no registration), and the
peak memory of the batch's workers on a short and a four times longer recording.

    python bench/bench_batch.py [--recordings 3] [--seconds 20] [--seed 10] [--workers 2]
                                [--out bench_out/batch]

Recordings are the calm gallery at 1280x720 (fisheye), seeds ``seed``, ``seed + 1``, ...,
rendered once into ``--out`` and reused; every painting of the scene is a reference.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import threading
import time
from datetime import date
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine  # noqa: E402

from gazemap.synth import SynthOptions, synthesize  # noqa: E402

GAZEMAP = [sys.executable, "-m", "gazemap.cli"]


def _render(out: Path, seed: int, seconds: float) -> Path:
    folder = out / "rec" / f"calm_{seed}_{seconds:g}s"
    if not folder.exists():
        synthesize(folder, SynthOptions(scene="calm", seconds=seconds, seed=seed))
    return folder


def _timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - t


def _peak_workers(cmd: list[str]) -> tuple[float, float]:
    """Wall time of ``cmd`` and the peak resident memory of its child processes (MiB)."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak = 0.0
    parent = psutil.Process(proc.pid)

    def watch() -> None:
        nonlocal peak
        while proc.poll() is None:
            try:
                kids = [c for c in parent.children() if "spawn_main" in " ".join(c.cmdline())]
                peak = max([peak] + [c.memory_info().rss / 2**20 for c in kids])
            except psutil.Error:
                pass
            time.sleep(0.1)

    th = threading.Thread(target=watch)
    th.start()
    proc.wait()
    th.join()
    return time.perf_counter() - t, peak


def _study(path: Path, recs: list[Path], extra: str = "") -> Path:
    refs = recs[0] / "references" / "*.png"
    path.write_text(f"recordings = {json.dumps([str(r) for r in recs])}\n"
                    f"references = [{json.dumps(str(refs))}]\n{extra}")
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--recordings", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("bench_out/batch"))
    args = ap.parse_args()
    out = args.out.resolve()
    recs = [_render(out, args.seed + k, args.seconds) for k in range(args.recordings)]
    frames = sum(len((r / "scene_timestamps.csv").read_text().splitlines()) - 1 for r in recs)
    rows = []

    for name in ("study_out", "one_by_one"):
        shutil.rmtree(out / name, ignore_errors=True)
    study = _study(out / "study.toml", recs)
    batch = [*GAZEMAP, "batch", str(study), "--out", str(out / "study_out"), "--workers", str(args.workers)]
    seconds, _ = _peak_workers(batch)
    rows.append(("batch, fresh", seconds))
    t = 0.0
    for rec in recs:
        dest = out / "one_by_one" / rec.name
        refs = sorted((recs[0] / "references").glob("*.png"))
        t += _timed([*GAZEMAP, "map", str(rec), *sum((["--reference", str(p)] for p in refs), []),
                     "--out", str(dest), "--no-cache", "--workers", str(args.workers)])
        t += _timed([*GAZEMAP, "analyze", str(dest)])
        t += _timed([*GAZEMAP, "report", str(dest)])
    rows.append(("map + analyze + report, one after another", t))
    rows.append(("batch again, nothing changed", _timed(batch)))
    aois = out / "aois.json"
    aois.write_text(json.dumps({"aois": [{"name": "centre", "reference": "coffee",
                                          "corners": [[100, 100], [500, 100], [500, 300], [100, 300]]}]}))
    other = _study(out / "study_aois.toml", recs, f'aois = "{aois}"\n')
    again = [*GAZEMAP, "batch", str(other), "--out", str(out / "study_out"), "--workers", str(args.workers)]
    rows.append(("batch with other AOIs", _timed(again)))
    memory = []
    for seconds_long in (args.seconds, 4 * args.seconds):
        rec = _render(out, args.seed, seconds_long)
        shutil.rmtree(out / "mem_out", ignore_errors=True)
        one = _study(out / "study_mem.toml", [rec])
        cmd = [*GAZEMAP, "batch", str(one), "--out", str(out / "mem_out"), "--workers", str(args.workers)]
        memory.append((seconds_long, _peak_workers(cmd)[1]))

    print(f"{args.recordings} calm recordings of {args.seconds:g} s at 1280x720 ({frames} frames), "
          f"{args.workers} workers; {machine()}, {date.today()}\n")
    print("| run | wall s | frames/s |\n|---|---|---|")
    for label, s in rows:
        print(f"| {label} | {s:.1f} | {frames / s:.1f} |")
    print("\n| recording | peak worker memory (MiB) |\n|---|---|")
    for s, mib in memory:
        print(f"| {s:g} s | {mib:.0f} |")


if __name__ == "__main__":
    main()
