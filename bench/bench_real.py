"""Whole jobs on the real recordings in ../shared/data: how fast, beside the naive peer,
and what share of the gaze got each status.

    python bench/bench_real.py [--data ../shared/data] [--turns 3] [--modes keyframe reference]

keyframe
    Each recording mapped onto its middle frame as the keyframe (the thesis's workflow,
    without ROIs: the whole undistorted frame is the reference), by gazemap and by the
    naive peer given that undistorted frame as its reference photo.
reference
    Each recording mapped onto a reference photo cut from one of its frames (what fills
    much of the view: the Neon wearer's view through a window, the Invisible wearer's
    monitor), by gazemap and by the naive peer (``bench/naive.py``: SIFT on every frame),
    with how far apart their positions on the reference lie (median and 95th percentile,
    % of the reference's width) where both mapped a sample.

No cache; ``--turns`` times each, the median time reported.  These recordings have no
ground truth: this measures speed, the two methods' agreement, and where gaze went.
To compare two versions of the code, run it from each in turn (``PYTHONPATH=other/src``),
twice: the machine's speed drifts within minutes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_mapping import machine  # noqa: E402
from naive import naive_map  # noqa: E402

import gazemap  # noqa: E402
from gazemap import open_recording  # noqa: E402
from gazemap.mapping import map_recording  # noqa: E402
from gazemap.mapping.keyframe import keyframe_aois, map_keyframe  # noqa: E402
from gazemap.references import load_reference  # noqa: E402
from gazemap.video import VideoReader  # noqa: E402

RECORDINGS = ("neon_multipart", "pupil_player_export_invisible")
CUTS = {"neon_multipart": (20, (250, 250, 1300, 950)),  # frame, (x0, y0, x1, y1) raw pixels
        "pupil_player_export_invisible": (0, (200, 140, 1070, 710))}


def _timed(job, turns: int):
    times, result = [], None
    for _ in range(turns):
        t = time.perf_counter()
        result = job()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def _statuses(result) -> str:
    shares = result.gaze["status"].value_counts(normalize=True)
    return ", ".join(f"{k} {v:.1%}" for k, v in shares.items())


def cut_reference(rec, name: str, out: Path) -> Path:
    """The reference photo of recording ``name``: a box of one of its frames (CUTS, raw
    pixels), cut from that frame undistorted at the lens's own scale at its centre (the
    largest upright box within the box's undistorted outline), written into ``out``.  A
    photo of what the box shows has no lens distortion; the raw box, bent by the Neon's
    lens, fits no homography (docs/decisions.md)."""
    frame, (x0, y0, x1, y1) = CUTS[name]
    p = rec.camera.camera_matrix
    with VideoReader(rec.video_path) as reader:
        img = reader.read(frame, gray=False)
    mx, my = rec.camera.undistortion_maps(p)
    flat = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    box = rec.camera.undistorted_from_raw(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float), p)
    u0, v0 = np.ceil(np.maximum(box[0], box[3] * [1, 0] + box[1] * [0, 1])).astype(int)
    u1, v1 = np.floor(np.minimum(box[2], box[1] * [1, 0] + box[3] * [0, 1])).astype(int)
    path = out / f"{name}_cut.png"
    cv2.imwrite(str(path), flat[v0:v1, u0:u1])  # the largest upright box inside the bent one
    return path


def _agreement(a, b, name: str, width: int) -> str:
    pa, pb = a.per_reference[name], b.per_reference[name]
    both = (a.gaze["status"] == "mapped").to_numpy() & np.isfinite(pb[["x", "y"]].to_numpy()).all(axis=1)
    if not both.any():
        return "—"
    d = np.hypot(pa["x"] - pb["x"], pa["y"] - pb["y"]).to_numpy()[both] / width * 100
    return f"{np.median(d):.2f} / {np.percentile(d, 95):.2f} %"


def _keyframe(name: str, rec, turns: int) -> None:
    frame = rec.frame_count // 2
    s, result = _timed(lambda: map_keyframe(rec, frame), turns)
    key, _ = keyframe_aois(rec, frame, None)
    ns, naive = _timed(lambda: naive_map(rec, [key]), turns)
    print(f"| {name} | keyframe {frame} | {rec.frame_count} | {rec.size[0]}x{rec.size[1]} | {s:.2f} | "
          f"{rec.frame_count / s:.1f} | {rec.frame_count / ns:.1f} | {ns / s:.1f}x | "
          f"{_agreement(result, naive, key.name, key.size[0])} | {_statuses(result)} |", flush=True)


def _reference(name: str, rec, turns: int, tmp: Path) -> None:
    ref = load_reference(cut_reference(rec, name, tmp))
    s, result = _timed(lambda: map_recording(rec, [ref]), turns)
    ns, naive = _timed(lambda: naive_map(rec, [ref]), turns)
    print(f"| {name} | cut {ref.size[0]}x{ref.size[1]} | {rec.frame_count} | {rec.size[0]}x{rec.size[1]} | "
          f"{s:.2f} | {rec.frame_count / s:.1f} | {rec.frame_count / ns:.1f} | {ns / s:.1f}x | "
          f"{_agreement(result, naive, ref.name, ref.size[0])} | {_statuses(result)} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--turns", type=int, default=3)
    ap.add_argument("--modes", nargs="+", choices=("keyframe", "reference"),
                    default=["keyframe", "reference"])
    args = ap.parse_args()
    print(f"# real recordings; gazemap from {Path(gazemap.__file__).parent}; {machine()}; {date.today()}\n")
    print("| recording | reference | frames | size | s (median) | frames/s | naive frames/s | ratio | "
          "gazemap vs naive (median / p95) | statuses |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in RECORDINGS:
            folder = args.data / name
            if not folder.is_dir():
                print(f"| {name} | not in {args.data} | | | | | | | | |")
                continue
            rec = open_recording(folder)
            if "keyframe" in args.modes:
                _keyframe(name, rec, args.turns)
            if "reference" in args.modes:
                _reference(name, rec, args.turns, Path(tmp))


if __name__ == "__main__":
    main()
