"""What the search around the gaze is worth: the synthetic scenes mapped with every
reference as usual, and again with no gaze hint for the tracker (no SIFT window around
the gaze, no whole-picture search there), scored against the truth.

    python bench/bench_gaze_search.py [--scenes calm fast crowd] [--seed 1] [--out bench_out]

Scenes are rendered as ``bench_mapping.py`` renders them (1280x720, the scene's default
length; kept in ``--out`` and reused).  Prints a Markdown table.  The hint is switched
off by replacing the job's per-frame gaze lookup, so everything else stays as it is.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine, recording, score  # noqa: E402

from gazemap import open_recording  # noqa: E402
from gazemap.mapping import jobs, map_recording  # noqa: E402
from gazemap.references import load_reference  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["calm", "fast", "crowd"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    args = ap.parse_args()
    print(f"# the search around the gaze; {machine()}; {date.today()}\n")
    print("| scene | gaze hint | F1 | located | median err % | p95 err % | false visible | mapping s |")
    print("|---|---|---|---|---|---|---|---|")
    with_hint = jobs.Job._gaze_at
    for scene in args.scenes:
        path = recording(args.out, scene, args.seed)
        refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
        for hint in (True, False):
            jobs.Job._gaze_at = with_hint if hint else (lambda self, index: None)  # type: ignore[method-assign]
            try:
                t = time.perf_counter()
                result = map_recording(open_recording(path), refs)
                seconds = time.perf_counter() - t
            finally:
                jobs.Job._gaze_at = with_hint  # type: ignore[method-assign]
            s = score(path, result, refs)
            print(f"| {scene} | {'yes' if hint else 'no'} | {s['f1']:.4f} | {s['located']:.3f} | "
                  f"{s['median_err_pct']:.4f} | {s['p95_err_pct']:.3f} | {s['false_visible']:.4f} | "
                  f"{seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
