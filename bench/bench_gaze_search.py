"""What the search around each frame's gaze is worth: the synthetic scenes mapped with
every reference as usual, with one place for the whole recording as the hint instead
(the median of its confident gaze: a hint that no ``--offset`` would change), and with
no hint at all (no SIFT window, no whole-picture search, no gaze motion for realigning),
each scored against the truth.

    python bench/bench_gaze_search.py [--scenes calm fast crowd] [--seeds 1] [--seconds S]
                                      [--out bench_out]

Scenes are rendered at 1280x720 (the scene's default length, or ``--seconds``; kept in
``--out`` and reused).  Prints a Markdown table.  The hint is changed by replacing the
job's per-frame gaze lookup (``Job._frame_gaze``), so everything else stays as it is.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine, score  # noqa: E402

from gazemap import open_recording  # noqa: E402
from gazemap.mapping import jobs, map_recording  # noqa: E402
from gazemap.references import load_reference  # noqa: E402
from gazemap.synth import SynthOptions, synthesize  # noqa: E402
from gazemap.tracking.state import FrameGaze  # noqa: E402

PER_FRAME = jobs.Job._frame_gaze


def _one_place(self: jobs.Job, start: int, count: int) -> FrameGaze:
    """Every frame's hint the median of the recording's confident gaze samples."""
    fg = PER_FRAME(self, start, count)
    g = self.rec.gaze
    ok = (g.confidence >= self.cfg.low_confidence) & np.isfinite(g.xy).all(axis=1)
    raw = np.broadcast_to(np.median(g.xy[ok], axis=0), fg.raw.shape).copy()
    return FrameGaze(raw, self.rec.camera.undistorted_from_raw(raw, self.p))


def _no_hint(self: jobs.Job, start: int, count: int) -> FrameGaze:
    fg = PER_FRAME(self, start, count)
    return FrameGaze(np.full_like(fg.raw, np.nan), np.full_like(fg.raw, np.nan))


HINTS = {"each frame's gaze": PER_FRAME, "one place (median gaze)": _one_place, "none": _no_hint}


def _recording(out: Path, scene: str, seed: int, seconds: float | None) -> Path:
    path = out / (f"{scene}_{seed}" + (f"_{seconds:g}s" if seconds else ""))
    if not (path / "truth" / "gaze.csv").is_file():
        synthesize(path, SynthOptions(scene=scene, seed=seed, seconds=seconds))
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["calm", "fast", "crowd"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    args = ap.parse_args()
    print(f"# the search around the gaze; {machine()}; {date.today()}\n")
    print("| scene | seed | hint | F1 | located | median err % | p95 err % | false visible | mapping s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene in args.scenes:
        for seed in args.seeds:
            path = _recording(args.out, scene, seed, args.seconds)
            refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
            for name, hint in HINTS.items():
                jobs.Job._frame_gaze = hint  # type: ignore[method-assign]
                try:
                    t = time.perf_counter()
                    result = map_recording(open_recording(path), refs)
                    seconds = time.perf_counter() - t
                finally:
                    jobs.Job._frame_gaze = PER_FRAME  # type: ignore[method-assign]
                s = score(path, result, refs)
                print(f"| {scene} | {seed} | {name} | {s['f1']:.4f} | {s['located']:.3f} | "
                      f"{s['median_err_pct']:.4f} | {s['p95_err_pct']:.3f} | {s['false_visible']:.4f} | "
                      f"{seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
