"""Accuracy and speed of gazemap's default mapping beside the naive per-frame-SIFT peer
and the thesis's chained method.

    python bench/bench_mapping.py [--scenes calm fast crowd walk walk_back] [--seed 1] [--out bench_out]
                                  [--no-naive] [--no-chain] [--no-keyframe]
                                  [--keyframe-only | --speed-only | --no-speed] [--repeats 3] [--floor]

Renders each scene once (1280x720, the scene's default length; kept in --out and
reused).  Reference mode: maps it with every painting as a reference by gazemap and the
naive peer.  Keyframe mode (the thesis's workflow): maps it onto the synthetic
keyframe with its paintings as ROIs by gazemap and by ``--method chain``.  Scores all
against the truth, then times the whole job (decode, track, map, write) with one
reference for gazemap and the peer on the calm clip, in turn, ``--repeats`` times, and
reports the medians and their ratio.  ``--floor`` adds a mapping whose every frame has
its true homography (``bench/floor.py``): the error and drift that frames alone leave.
``--against SRC`` (with the speed run) also times, in each turn, the same whole job by
this tree's gazemap and by the one in the source folder ``SRC`` (another checkout's
``src``), each in a fresh process, and prints both trees' frames/s and CPU seconds:
two versions of the code compared on the same machine at the same time.
Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).parent))

from floor import floor_map  # noqa: E402
from naive import naive_map  # noqa: E402

from gazemap import __version__, open_recording  # noqa: E402
from gazemap.mapping import map_keyframe, map_recording, write_result  # noqa: E402
from gazemap.mapping.chain import map_chain  # noqa: E402
from gazemap.references import load_reference  # noqa: E402
from gazemap.synth import SynthOptions, synthesize  # noqa: E402
from gazemap.synth.score import score_keyframe, score_mapping  # noqa: E402

KEYS = ("f1", "located", "median_err_pct", "p95_err_pct", "false_visible", "drift_ratio",
        "drift_per_reference")


def machine() -> str:
    cpu = platform.processor() or "cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, OpenCV {cv2.__version__}"


def recording(out: Path, scene: str, seed: int) -> Path:
    path = out / scene
    if not (path / "truth" / "gaze.csv").is_file():
        synthesize(path, SynthOptions(scene=scene, seed=seed))
    return path


def score(path: Path, result, refs) -> dict:
    return score_mapping(path, result.gaze, result.per_reference, {r.name: r.size[0] for r in refs})


def _fmt(v) -> str:
    return "—" if v is None or v != v else f"{v:.3f}"


METHODS = {
    "gazemap": lambda path, rec, refs: map_recording(rec, refs),
    "naive SIFT": lambda path, rec, refs: naive_map(rec, refs),
    "true homographies": floor_map,
}
"""The reference-mode mappings compared, each given the clip's folder, recording and references."""


def accuracy(scenes: list[str], out: Path, seed: int, naive: bool, floor: bool = False) -> list[dict]:
    rows = []
    for scene in scenes:
        path = recording(out, scene, seed)
        rec = open_recording(path)
        refs = [load_reference(p) for p in sorted((path / "references").glob("*.png"))]
        methods = ["gazemap"] + ["naive SIFT"] * naive + ["true homographies"] * floor
        for method in methods:
            result = METHODS[method](path, rec, refs)
            rows.append({"scene": scene, "method": method, "refs": len(refs),
                         "fps": result.run["frames_per_second"], **score(path, result, refs)})
        print(json.dumps(rows[-len(methods):], default=float), file=sys.stderr)
    return rows


def keyframe_accuracy(scenes: list[str], out: Path, seed: int, chain: bool) -> list[dict]:
    """Keyframe mode: gazemap's default method and the thesis's chain, same keyframe and ROIs."""
    rows = []
    for scene in scenes:
        path = recording(out, scene, seed)
        rec = open_recording(path)
        kf = json.loads((path / "truth" / "keyframe_aois.json").read_text())
        aspect = {}
        for a in kf["aois"]:
            img = cv2.imread(str(path / "references" / f"{a['name']}.png"))
            aspect[a["name"]] = img.shape[0] / img.shape[1]
        ours = map_keyframe(rec, kf["keyframe"], kf["aois"])
        rows.append({"scene": scene, "method": "gazemap (keyframe)", "refs": len(kf["aois"]),
                     "fps": ours.run["frames_per_second"], **score_keyframe(path, ours.gaze, aspect)})
        if chain:
            thesis = map_chain(rec, kf["keyframe"], kf["aois"])
            rows.append({"scene": scene, "method": f"chain ({thesis.run['features']})",
                         "refs": len(kf["aois"]),
                         "fps": thesis.run["frames_per_second"], **score_keyframe(path, thesis.gaze, aspect)})
        print(json.dumps(rows[-2:] if chain else rows[-1:], default=float), file=sys.stderr)
    return rows


def _table(rows: list[dict], what: str) -> None:
    print(f"| scene | method | {what} | F1 | located | median err % | p95 err % | false visible | "
          "drift (last/first fifth) | drift per painting | frames/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {r['method']} | {r['refs']} | " + " | ".join(_fmt(r.get(k)) for k in KEYS)
              + f" | {r['fps']:.1f} |")


# the whole job of _speed_clip's clip and reference, timed in a fresh process: frames/s, CPU s
_JOB = """
import sys, tempfile, time
from pathlib import Path
from gazemap import open_recording
from gazemap.mapping import map_recording, write_result
from gazemap.references import load_reference
path, ref = Path(sys.argv[1]), load_reference(sys.argv[2])
with tempfile.TemporaryDirectory() as tmp:
    t, c = time.perf_counter(), time.process_time()
    write_result(map_recording(open_recording(path), [ref]), Path(tmp) / "o")
    print(open_recording(path).frame_count / (time.perf_counter() - t), time.process_time() - c)
"""


def _speed_clip(out: Path, seed: int) -> tuple[Path, Path]:
    """The calm clip and the reference of its first dwell."""
    path = recording(out, "calm", seed)
    first = json.loads((path / "truth" / "scene.json").read_text())["dwells"][0]["target"]
    return path, path / "references" / f"{first}.png"


def _job_from(src: Path, path: Path, ref: Path) -> tuple[float, float]:
    """frames/s and CPU seconds of the whole job by the gazemap in the folder ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    done = subprocess.run([sys.executable, "-c", _JOB, str(path), str(ref)], env=env,
                          capture_output=True, text=True, check=True)
    fps, cpu = done.stdout.split()[-2:]
    return float(fps), float(cpu)


def speed(out: Path, seed: int, repeats: int = 3, against: Path | None = None
          ) -> tuple[list[float], list[float], dict[str, list[tuple[float, float]]]]:
    """Whole job with one reference: gazemap (map + write) and the naive peer, timed in
    turn ``repeats`` times (this shared machine's speed drifts within minutes); with
    ``against``, also this tree's and that source folder's gazemap in fresh processes."""
    path, ref_path = _speed_clip(out, seed)
    rec = open_recording(path)
    ref = load_reference(ref_path)
    ours, peer = [], []
    trees = {} if against is None else {"this tree": Path(__file__).resolve().parents[1] / "src",
                                        str(against): against}
    fresh: dict[str, list[tuple[float, float]]] = {name: [] for name in trees}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            write_result(map_recording(open_recording(path), [ref]), Path(tmp) / "o")
            ours.append(rec.frame_count / (time.perf_counter() - t))
        for name, src in trees.items():
            fresh[name].append(_job_from(src, path, ref_path))
        t = time.perf_counter()
        naive_map(rec, [ref])
        peer.append(rec.frame_count / (time.perf_counter() - t))
    return ours, peer, fresh


def _fresh_line(fresh: dict[str, list[tuple[float, float]]]) -> str:
    parts = []
    for name, turns in fresh.items():
        fps, cpu = zip(*turns, strict=True)
        parts.append(f"{name} {statistics.median(fps):.1f} frames/s, CPU {statistics.median(cpu):.2f} s "
                     f"(turns: {', '.join(f'{f:.1f}' for f in fps)} frames/s; "
                     f"{', '.join(f'{c:.2f}' for c in cpu)} s)")
    return "In turn, each in a fresh process, medians: " + "; ".join(parts)


def _speed_line(ours: list[float], peer: list[float]) -> str:
    each = ", ".join(f"{o:.1f}/{p:.1f} ({o / p:.1f}x)" for o, p in zip(ours, peer, strict=True))
    mo, mp = statistics.median(ours), statistics.median(peer)
    return (f"Whole job, 1280x720, one reference, calm clip, median of {len(ours)} turns: gazemap "
            f"{mo:.1f} frames/s, naive SIFT {mp:.1f} frames/s, ratio {mo / mp:.1f}x "
            f"(each turn, gazemap/naive: {each})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["calm", "fast", "crowd", "walk", "walk_back"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out"))
    ap.add_argument("--no-naive", action="store_true", help="skip the naive peer's accuracy runs")
    ap.add_argument("--no-chain", action="store_true", help="skip the thesis's chain method")
    ap.add_argument("--no-keyframe", action="store_true", help="skip keyframe mode altogether")
    ap.add_argument("--keyframe-only", action="store_true",
                    help="only keyframe mode (gazemap beside the chain), no speed run")
    ap.add_argument("--speed-only", action="store_true", help="only the whole-job speed run")
    ap.add_argument("--no-speed", action="store_true",
                    help="skip the whole-job speed run (accuracy on other seeds, held aside)")
    ap.add_argument("--repeats", type=int, default=3, help="turns of the speed run (median reported)")
    ap.add_argument("--floor", action="store_true",
                    help="also map with every frame's true homography (bench/floor.py): what frames allow")
    ap.add_argument("--against", type=Path, metavar="SRC",
                    help="also time the whole job by this tree and by the gazemap in SRC, in turn")
    args = ap.parse_args()
    if args.speed_only:
        print(f"gazemap {__version__}, {time.strftime('%Y-%m-%d')}, {machine()}\n")
        _print_speed(args)
        return
    rows = [] if args.keyframe_only else accuracy(args.scenes, args.out, args.seed, not args.no_naive,
                                                   args.floor)
    kf_rows = [] if args.no_keyframe else keyframe_accuracy(args.scenes, args.out, args.seed,
                                                            not args.no_chain)
    print(f"gazemap {__version__}, {time.strftime('%Y-%m-%d')}, {machine()}\n")
    if rows:
        print("Reference mode (every painting a reference):\n")
        _table(rows, "refs")
    if kf_rows:
        print("\nKeyframe mode (the synthetic keyframe, its paintings as ROIs):\n")
        _table(kf_rows, "ROIs")
    if args.keyframe_only or args.no_speed:
        return
    print()
    _print_speed(args)


def _print_speed(args: argparse.Namespace) -> None:
    ours, peer, fresh = speed(args.out, args.seed, args.repeats, args.against)
    print(_speed_line(ours, peer))
    if fresh:
        print(_fresh_line(fresh))


if __name__ == "__main__":
    main()
