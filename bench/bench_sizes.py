"""The synthetic scenes at the devices' sizes: the whole job (decode, track, map, write)
by gazemap and by the naive peer in the same run, and both scored against the truth.

    python bench/bench_sizes.py [--clips closeup:fisheye closeup:1920x1080 closeup:neon ...]
                                [--seconds 10] [--seed 1] [--out bench_out/sizes]

A clip is ``scene:lens`` (``fisheye``, ``pinhole``, ``neon`` 1600x1200, ``invisible``
1088x1080, each at its own size) or ``scene:WxH`` (the thesis's fisheye scaled to that
size).  Each is rendered once into ``--out`` and reused.  gazemap maps with every
reference of the scene and no cache, in a fresh process of its own; the naive peer
(``bench/naive.py``) likewise.  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from datetime import date
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine  # noqa: E402

from gazemap.synth import SynthOptions, synthesize  # noqa: E402

DEFAULT_CLIPS = ["calm:fisheye", "closeup:fisheye", "closeup:1920x1080", "closeup:neon", "closeup:invisible",
                 "calm:1920x1080", "calm:neon"]

_JOB = """
import json, sys, time
sys.path.insert(0, {bench!r})
from pathlib import Path
from gazemap import open_recording
from gazemap.mapping import map_recording, write_result
from gazemap.references import load_reference
from gazemap.synth.score import score_mapping
from naive import naive_map
rec_dir, method, out = Path({rec!r}), {method!r}, Path({out!r})
refs = [load_reference(p) for p in sorted((rec_dir / "references").glob("*.png"))]
t = time.perf_counter()
rec = open_recording(rec_dir)
result = map_recording(rec, refs) if method == "gazemap" else naive_map(rec, refs)
if method == "gazemap":
    write_result(result, out)
seconds = time.perf_counter() - t
s = score_mapping(rec_dir, result.gaze, result.per_reference, {{r.name: r.size[0] for r in refs}})
print(json.dumps({{"fps": rec.frame_count / seconds, **{{k: s[k] for k in
      ("f1", "located", "median_err_pct", "p95_err_pct", "false_visible")}}}}))
"""


def _render(out: Path, clip: str, seconds: float, seed: int) -> Path:
    scene, how = clip.split(":")
    path = out / f"{scene}_{how}_{seed}"
    if not (path / "truth" / "gaze.csv").is_file():
        if "x" in how:
            w, h = (int(v) for v in how.split("x"))
            opt = SynthOptions(scene=scene, seconds=seconds, seed=seed, width=w, height=h)
        else:
            opt = SynthOptions(scene=scene, seconds=seconds, seed=seed, lens=how)
        synthesize(path, opt)
    return path


def _run(rec: Path, method: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        code = _JOB.format(bench=str(Path(__file__).parent), rec=str(rec), method=method,
                           out=str(Path(tmp) / "o"))
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", nargs="+", default=DEFAULT_CLIPS)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out") / "sizes")
    ap.add_argument("--no-naive", action="store_true")
    args = ap.parse_args()
    print(f"# synthetic clips at device sizes; {machine()}; {date.today()}; seed {args.seed}, "
          f"{args.seconds:g} s\n")
    print("| clip | size | gazemap frames/s | naive frames/s | ratio | gazemap F1 / located / median / p95 % "
          "| naive F1 / located / median / p95 % |")
    print("|---|---|---|---|---|---|---|")
    for clip in args.clips:
        rec = _render(args.out, clip, args.seconds, args.seed)
        size = json.loads((rec / "camera.json").read_text())
        g = _run(rec, "gazemap")
        n = None if args.no_naive else _run(rec, "naive")

        def acc(r: dict) -> str:
            return (f"{r['f1']:.4f} / {r['located']:.3f} / {r['median_err_pct']:.3f} / "
                    f"{r['p95_err_pct']:.3f}")

        print(f"| {clip} | {size['width']}x{size['height']} | {g['fps']:.1f} | "
              f"{n['fps'] if n else float('nan'):.1f} | {g['fps'] / n['fps'] if n else float('nan'):.1f}x | "
              f"{acc(g)} | {acc(n) if n else '—'} |", flush=True)


if __name__ == "__main__":
    main()
