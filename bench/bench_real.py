"""Whole keyframe-mode jobs on the real recordings in ../shared/data: how fast, and what
share of the gaze got each status.

    python bench/bench_real.py [--data ../shared/data] [--turns 3]

Each recording is mapped onto its middle frame as the keyframe (the thesis's workflow,
without ROIs: the whole undistorted frame is the reference), no cache, ``--turns``
times; the median time is reported.  These recordings have no ground truth, so this
measures speed and says where gaze went, not accuracy.  To compare two versions of the
code, run it from each in turn (``PYTHONPATH=other/src``), twice: the machine's speed
drifts within minutes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import _machine  # noqa: E402

import gazemap  # noqa: E402
from gazemap import open_recording  # noqa: E402
from gazemap.mapping.keyframe import map_keyframe  # noqa: E402

RECORDINGS = ("neon_multipart", "pupil_player_export_invisible")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--turns", type=int, default=3)
    args = ap.parse_args()
    print(f"# keyframe mode on real recordings; gazemap from {Path(gazemap.__file__).parent}; "
          f"{_machine()}; {date.today()}\n")
    print("| recording | camera | frames | size | keyframe | s (median) | frames/s | statuses |")
    print("|---|---|---|---|---|---|---|---|")
    for name in RECORDINGS:
        folder = args.data / name
        if not folder.is_dir():
            print(f"| {name} | not in {args.data} | | | | | | |")
            continue
        rec = open_recording(folder)
        key = rec.frame_count // 2
        times = []
        for _ in range(args.turns):
            t = time.perf_counter()
            result = map_keyframe(rec, key)
            times.append(time.perf_counter() - t)
        s = statistics.median(times)
        shares = result.gaze["status"].value_counts(normalize=True)
        statuses = ", ".join(f"{k} {v:.1%}" for k, v in shares.items())
        print(f"| {name} | {rec.camera.model} | {rec.frame_count} | {rec.size[0]}x{rec.size[1]} | {key} | "
              f"{s:.2f} | {rec.frame_count / s:.1f} | {statuses} |", flush=True)


if __name__ == "__main__":
    main()
