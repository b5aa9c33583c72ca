"""What each added reference costs, and the part of it the whole-picture search takes.

    python bench/bench_references.py [--scene calm] [--seed 1] [--out bench_out] [--turns 2]

On one synthetic recording (rendered as by ``bench_mapping.py`` and reused): the whole
mapping job with 1, 2, ... of its paintings as references (all of them last), each
once with the whole-picture search (``TrackerConfig.whole_search``) and once without,
in turn, ``--turns`` times; no cache.  Prints each setting's median time and
frames/s, and the search's share of the job.  Run it alone: the machine's speed drifts
within minutes, which is why the two settings alternate.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine, recording  # noqa: E402

from gazemap import open_recording  # noqa: E402
from gazemap.mapping import MapConfig, map_recording  # noqa: E402
from gazemap.references import load_reference  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="calm")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--turns", type=int, default=2)
    args = ap.parse_args()
    path = recording(args.out, args.scene, args.seed)
    rec = open_recording(path)
    refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
    base = MapConfig()
    configs = {on: dataclasses.replace(base, tracker=dataclasses.replace(base.tracker, whole_search=on))
               for on in (True, False)}
    print(f"# {args.scene} (seed {args.seed}), {rec.frame_count} frames; {machine()}; {date.today()}\n")
    print("| references | with whole-picture search, s | without, s | frames/s with | search's share |")
    print("|---|---|---|---|---|")
    for n in range(1, len(refs) + 1):
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(args.turns):
            for on, config in configs.items():
                t = time.perf_counter()
                map_recording(rec, refs[:n], config=config)
                times[on].append(time.perf_counter() - t)
        with_s, without_s = statistics.median(times[True]), statistics.median(times[False])
        print(f"| {n} | {with_s:.2f} | {without_s:.2f} | {rec.frame_count / with_s:.1f} | "
              f"{(with_s - without_s) / with_s:.0%} |", flush=True)


if __name__ == "__main__":
    main()
