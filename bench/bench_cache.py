"""How much faster a second run is when the cache holds the first one's results.

    python bench/bench_cache.py [--scene calm] [--seed 1] [--out bench_out]

On one synthetic recording (rendered as by ``bench_mapping.py`` and reused): the whole
job (map and write) with every painting as a reference into an empty cache, then again
with other AOIs, over a section, and with one more reference; then keyframe mode with
its ROIs, and again with one ROI more (only the new ROI's plane is computed).  Prints
each run's time and its speed-up over the first run of its kind.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine, recording  # noqa: E402

from gazemap import open_recording  # noqa: E402
from gazemap.mapping import AOI, map_keyframe, map_recording, write_result  # noqa: E402
from gazemap.references import load_reference  # noqa: E402


def _timed(job, out: Path) -> tuple[float, dict]:
    t = time.perf_counter()
    result = job()
    write_result(result, out)
    return time.perf_counter() - t, result.run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="calm")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    args = ap.parse_args()
    path = recording(args.out, args.scene, args.seed)
    rec = open_recording(path)
    refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
    w, h = refs[0].size
    halves = [AOI("left", refs[0].name, [[-0.5, -0.5], [w / 2, -0.5], [w / 2, h - 0.5], [-0.5, h - 0.5]]),
              AOI("right", refs[0].name, [[w / 2, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5],
                                          [w / 2, h - 0.5]])]
    section = (rec.frame_count // 3, 2 * rec.frame_count // 3)
    kf = json.loads((path / "truth" / "keyframe_aois.json").read_text())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache, outs = Path(tmp) / "cache", Path(tmp)
        # (what, job, index of the run without the cache doing the same work)
        runs = [
            ("reference mode, empty cache", lambda: map_recording(rec, refs[:-1], cache_dir=cache), None),
            ("same references, other AOIs", lambda: map_recording(rec, refs[:-1], halves, cache_dir=cache),
             0),
            ("a section (the middle third), no cache", lambda: map_recording(rec, refs[:-1], frames=section),
             None),
            ("the same section from the cache",
             lambda: map_recording(rec, refs[:-1], frames=section, cache_dir=cache), 2),
            ("one reference more (the others from the cache)",
             lambda: map_recording(rec, refs, cache_dir=cache), None),
            ("keyframe mode, all ROIs but one, empty cache",
             lambda: map_keyframe(rec, kf["keyframe"], kf["aois"][:-1], cache_dir=cache), None),
            ("keyframe mode, other AOIs: one ROI more (the others' planes from the cache)",
             lambda: map_keyframe(rec, kf["keyframe"], kf["aois"], cache_dir=cache), None),
        ]
        for k, (what, job, base) in enumerate(runs):
            secs, run = _timed(job, outs / f"o{k}")
            rows.append((what, secs, run.get("reference_chunks_from_cache", 0), base))
            print(json.dumps(rows[-1]), file=sys.stderr)
    print(f"Machine: {machine()}; scene {args.scene}, {rec.frame_count} frames, "
          f"{len(refs) - 1} references ({len(refs)} with one more), {len(kf['aois'])} keyframe ROIs\n")
    print("| run | seconds | chunk x reference results from the cache | "
          "speed-up over the same work uncached |")
    print("|---|---|---|---|")
    for what, secs, cached, base in rows:
        up = "—" if base is None else f"{rows[base][1] / secs:.1f}x"
        print(f"| {what} | {secs:.2f} | {cached} | {up} |")


if __name__ == "__main__":
    main()
