"""The synthetic scenes at the devices' sizes and the real recordings: the whole job
(decode, track, map, write) by gazemap and by the naive peer in the same run, the
synthetic ones scored against the truth, the real ones by how far the two agree.

    python bench/bench_sizes.py [--clips closeup:fisheye closeup:1920x1080 closeup:neon ...
                                 real:neon_multipart keyframe:neon_multipart ...]
                                [--seconds 10] [--seed 1] [--out bench_out/sizes]

A clip is ``scene:lens`` (``fisheye``, ``pinhole``, ``neon`` 1600x1200, ``invisible``
1088x1080, each at its own size), ``scene:WxH`` (the thesis's fisheye scaled to that
size), either followed by ``:one`` (mapped with the one reference the gaze rests on
most, the peer too), ``real:NAME`` (a recording in ../shared/data mapped onto a reference
photo cut from one of its frames, as ``bench_real.py`` cuts it) or ``keyframe:NAME`` (the
same recording in keyframe mode, onto its middle frame undistorted, the peer given that
frame as its photo).  Each synthetic clip is rendered
once into ``--out`` and reused.  gazemap maps with every reference of the scene and no
cache, in a fresh process of its own; the naive peer (``bench/naive.py``) likewise.
Prints a Markdown table; for a real recording the accuracy columns give the median and
95th percentile of the distance between gazemap's and the peer's positions (% of the
reference's width) where both mapped a sample.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from datetime import date
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine  # noqa: E402
from bench_real import CUTS, cut_reference  # noqa: E402

from gazemap import open_recording  # noqa: E402
from gazemap.synth import SynthOptions, synthesize  # noqa: E402

DEFAULT_CLIPS = ["calm:fisheye", "closeup:fisheye", "closeup:1920x1080", "closeup:neon", "closeup:invisible",
                 "calm:1920x1080", "calm:neon", "real:neon_multipart", "real:pupil_player_export_invisible"]

_JOB = """
import json, sys, time
sys.path.insert(0, {bench!r})
from pathlib import Path
from gazemap import open_recording
from gazemap.mapping import map_recording, write_result
from gazemap.references import load_reference
from gazemap.synth.score import score_mapping
from naive import naive_map
from gazemap.mapping.keyframe import keyframe_aois, map_keyframe
rec_dir, method, out, cut, only = Path({rec!r}), {method!r}, Path({out!r}), {cut!r}, {only!r}
keyframe = {keyframe!r}
refs = [load_reference(p) for p in ([cut] if cut else sorted((rec_dir / "references").glob("*.png")))
        ] if keyframe is None else []
refs = [r for r in refs if not only or r.name == only]
t = time.perf_counter()
rec = open_recording(rec_dir)
if keyframe is not None:
    refs = [keyframe_aois(rec, keyframe, None)[0]]
    result = map_keyframe(rec, keyframe) if method == "gazemap" else naive_map(rec, refs)
else:
    result = map_recording(rec, refs) if method == "gazemap" else naive_map(rec, refs)
if method == "gazemap":
    write_result(result, out)
seconds = time.perf_counter() - t
if cut or keyframe is not None:
    mapped = result.gaze["status"].to_numpy() == "mapped"
    xy = result.per_reference[refs[0].name][["x", "y"]].to_numpy(dtype=float, copy=True)
    xy[~mapped] = float("nan")
    print(json.dumps({{"fps": rec.frame_count / seconds, "xy": xy.tolist(), "width": refs[0].size[0]}}))
else:
    s = score_mapping(rec_dir, result.gaze, result.per_reference, {{r.name: r.size[0] for r in refs}})
    print(json.dumps({{"fps": rec.frame_count / seconds, **{{k: s[k] for k in
          ("f1", "located", "median_err_pct", "p95_err_pct", "false_visible")}}}}))
"""


def _render(out: Path, clip: str, seconds: float, seed: int) -> Path:
    scene, how = clip.split(":")[:2]
    path = out / f"{scene}_{how}_{seed}"
    if not (path / "truth" / "gaze.csv").is_file():
        if "x" in how:
            w, h = (int(v) for v in how.split("x"))
            opt = SynthOptions(scene=scene, seconds=seconds, seed=seed, width=w, height=h)
        else:
            opt = SynthOptions(scene=scene, seconds=seconds, seed=seed, lens=how)
        synthesize(path, opt)
    return path


def _most_gazed(rec: Path) -> str:
    """The reference the truth's gaze rests on most."""
    aoi = pd.read_csv(rec / "truth" / "gaze.csv", keep_default_na=False)["aoi"].astype(str)
    return str(aoi[aoi != ""].value_counts().index[0])


def _run(rec: Path, method: str, cut: Path | None = None, only: str = "",
         keyframe: int | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        code = _JOB.format(bench=str(Path(__file__).parent), rec=str(rec), method=method,
                           out=str(Path(tmp) / "o"), cut=str(cut) if cut else "", only=only,
                           keyframe=keyframe)
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{method} on {rec}: {done.stderr.strip().splitlines()[-1]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _acc(r: dict) -> str:
    return f"{r['f1']:.4f} / {r['located']:.3f} / {r['median_err_pct']:.3f} / {r['p95_err_pct']:.3f}"


def _agreement(g: dict, n: dict) -> str:
    d = np.hypot(*(np.asarray(g["xy"], float) - np.asarray(n["xy"], float)).T) / g["width"] * 100
    d = d[np.isfinite(d)]
    return f"{np.median(d):.2f} / {np.percentile(d, 95):.2f} ({d.size} samples)" if d.size else "—"


def _row(clip: str, size: str, g: dict, n: dict | None, accuracy: tuple[str, str]) -> str:
    fps_n = f"{n['fps']:.1f}" if n else "—"
    ratio = f"{g['fps'] / n['fps']:.1f}x" if n else "—"
    return f"| {clip} | {size} | {g['fps']:.1f} | {fps_n} | {ratio} | {accuracy[0]} | {accuracy[1]} |"


def _real(clip: str, data: Path, naive: bool, tmp: Path) -> str:
    kind, name = clip.split(":", 1)
    if name not in CUTS or not (data / name).is_dir():
        return f"| {clip} | not in {data} | | | | | |"
    rec = open_recording(data / name)
    if kind == "keyframe":  # the middle frame, undistorted, as the reference (bench_real.py's)
        frame = rec.frame_count // 2
        g = _run(data / name, "gazemap", keyframe=frame)
        n = _run(data / name, "naive", keyframe=frame) if naive else None
        clip = f"{clip} (frame {frame})"
    else:
        cut = cut_reference(rec, name, tmp)
        g = _run(data / name, "gazemap", cut)
        n = _run(data / name, "naive", cut) if naive else None
    agree = f"agrees with naive {_agreement(g, n)}" if n else "—"
    return _row(clip, f"{rec.size[0]}x{rec.size[1]}", g, n, (agree, "no truth"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", nargs="+", default=DEFAULT_CLIPS)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("bench_out") / "sizes")
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--no-naive", action="store_true")
    args = ap.parse_args()
    print(f"# synthetic clips at device sizes and real recordings; {machine()}; {date.today()}; "
          f"seed {args.seed}, {args.seconds:g} s\n")
    print("| clip | size | gazemap frames/s | naive frames/s | ratio | gazemap F1 / located / median / p95 % "
          "| naive F1 / located / median / p95 % |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for clip in args.clips:
            if clip.startswith(("real:", "keyframe:")):
                print(_real(clip, args.data, not args.no_naive, Path(tmp)), flush=True)
                continue
            rec = _render(args.out, clip, args.seconds, args.seed)
            size = json.loads((rec / "camera.json").read_text())
            only = _most_gazed(rec) if clip.endswith(":one") else ""
            g = _run(rec, "gazemap", only=only)
            n = None if args.no_naive else _run(rec, "naive", only=only)
            clip = f"{clip} ({only})" if only else clip
            print(_row(clip, f"{size['width']}x{size['height']}", g, n, (_acc(g), _acc(n) if n else "—")),
                  flush=True)


if __name__ == "__main__":
    main()
