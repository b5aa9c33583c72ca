"""Accuracy and speed of gazemap's default mapping beside the naive per-frame-SIFT peer.

    python bench/bench_mapping.py [--scenes calm fast crowd walk] [--seed 1] [--out bench_out]

Renders each scene once (1280x720, the scene's default length; kept in --out and
reused), maps it with every painting as a reference by both methods, scores both
against the truth, then times the whole job (decode, track, map, write) with one
reference for both on the calm clip.  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).parent))

from naive import naive_map  # noqa: E402

from gazemap import __version__, open_recording  # noqa: E402
from gazemap.mapping import map_recording, write_result  # noqa: E402
from gazemap.references import load_reference  # noqa: E402
from gazemap.synth import SynthOptions, synthesize  # noqa: E402
from gazemap.synth.score import score_mapping  # noqa: E402

KEYS = ("f1", "located", "median_err_pct", "p95_err_pct", "false_visible", "drift_ratio")


def _machine() -> str:
    cpu = platform.processor() or "cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, OpenCV {cv2.__version__}"


def _recording(out: Path, scene: str, seed: int) -> Path:
    path = out / scene
    if not (path / "truth" / "gaze.csv").is_file():
        synthesize(path, SynthOptions(scene=scene, seed=seed))
    return path


def _score(path: Path, result, refs) -> dict:
    return score_mapping(path, result.gaze, result.per_reference, {r.name: r.size[0] for r in refs})


def _fmt(v) -> str:
    return "—" if v is None or v != v else f"{v:.3f}"


def accuracy(scenes: list[str], out: Path, seed: int, naive: bool) -> list[dict]:
    rows = []
    for scene in scenes:
        path = _recording(out, scene, seed)
        rec = open_recording(path)
        refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
        ours = map_recording(rec, refs)
        rows.append({"scene": scene, "method": "gazemap", "refs": len(refs),
                     "fps": ours.run["frames_per_second"], **_score(path, ours, refs)})
        if naive:
            peer = naive_map(rec, refs)
            rows.append({"scene": scene, "method": "naive SIFT", "refs": len(refs),
                         "fps": peer.run["frames_per_second"], **_score(path, peer, refs)})
        print(json.dumps(rows[-2:] if naive else rows[-1:], default=float), file=sys.stderr)
    return rows


def speed(out: Path, seed: int) -> tuple[float, float]:
    """Whole job with one reference: gazemap (map + write) and the naive peer."""
    path = _recording(out, "calm", seed)
    rec = open_recording(path)
    truth = json.loads((path / "truth" / "scene.json").read_text())
    first = truth["dwells"][0]["target"]
    ref = load_reference(path / "references" / f"{first}.png")
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        write_result(map_recording(open_recording(path), [ref]), Path(tmp) / "o")
        ours = rec.frame_count / (time.perf_counter() - t)
    t = time.perf_counter()
    naive_map(rec, [ref])
    peer = rec.frame_count / (time.perf_counter() - t)
    return ours, peer


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["calm", "fast", "crowd", "walk"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--no-naive", action="store_true", help="skip the naive peer's accuracy runs")
    args = ap.parse_args()
    rows = accuracy(args.scenes, args.out, args.seed, not args.no_naive)
    ours, peer = speed(args.out, args.seed)
    print(f"gazemap {__version__}, {time.strftime('%Y-%m-%d')}, {_machine()}\n")
    print("| scene | method | refs | F1 | located | median err % | p95 err % | false visible | "
          "drift (last/first fifth) | frames/s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['method']} | {r['refs']} | " + " | ".join(_fmt(r.get(k)) for k in KEYS)
              + f" | {r['fps']:.1f} |")
    print(f"\nWhole job, 1280x720, one reference, calm clip: gazemap {ours:.1f} frames/s, "
          f"naive SIFT {peer:.1f} frames/s, ratio {ours / peer:.1f}x")


if __name__ == "__main__":
    main()
