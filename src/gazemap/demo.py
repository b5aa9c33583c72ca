"""``make demo``: synthesize a gallery recording, map its gaze, print the accuracy."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

from .cli import main as cli
from .synth.score import truth_annotations


def _accuracy(rec: Path, out: Path) -> None:
    from .references import load_reference
    from .synth.score import score_mapping

    refs = sorted((rec / "references").glob("*.png"))
    gaze = pd.read_csv(out / "gaze.csv", keep_default_na=False)
    gaze["aoi"] = gaze["aoi"].astype(str)
    per = {p.stem: pd.read_csv(out / p.stem / "gaze.csv") for p in refs}
    widths = {p.stem: load_reference(p).size[0] for p in refs}
    s = score_mapping(rec, gaze, per, widths)
    print("\naccuracy against the synthetic truth (samples with confidence >= 0.6):")
    print(f"  AOI hits: F1 {s['f1']:.3f} (precision {s['precision']:.3f}, recall {s['recall']:.3f})")
    print(f"  samples on a painting located: {s['located']:.1%}")
    print(f"  location error: median {s['median_err_pct']:.2f} %, 95th percentile "
          f"{s['p95_err_pct']:.2f} % of the reference width")
    print(f"  reference reported visible while out of view: {s['false_visible']:.2%} of samples")


def own_clock_table(rec: Path, path: Path, clock_s: float = 92.458) -> Path:
    """The recording's gaze as another tool exports it: a tab-separated table with a
    millisecond clock of its own (``clock_s`` ahead of the video's) and normalized
    coordinates with the origin at the top, for the README's walk through the generic
    route."""
    gaze = pd.read_csv(rec / "gaze.csv")
    first = pd.read_csv(rec / "scene_timestamps.csv")["timestamp"].iloc[0]
    camera = json.loads((rec / "camera.json").read_text())
    w, h = camera["width"], camera["height"]
    table = pd.DataFrame({"time_ms": (gaze["timestamp"] - first + clock_s) * 1000.0,
                          "norm_x": (gaze["x"] + 0.5) / w, "norm_y": (gaze["y"] + 0.5) / h,
                          "quality": gaze["confidence"]})
    path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(path, sep="\t", index=False, float_format="%.6f")
    return path


def run(out: Path) -> int:
    """``make demo``: render a synthetic recording into ``out``, show its summary, map it onto
    its paintings and make the results and the report; returns the exit code."""
    rec, mapped = out / "recording", out / "mapped"
    steps = [["synth", str(rec), "--scene", "calm", "--seconds", "10", "--size", "1280x720"]]
    for step in steps + [["info", str(rec)]]:
        if step[0] == "synth" and (rec / "truth" / "gaze.csv").is_file():
            continue  # rendered by an earlier demo
        print(f"\n$ gazemap {' '.join(step)}", flush=True)
        if cli(step):
            return 2
    refs = sorted(str(p) for p in (rec / "references").glob("*.png"))
    step = ["map", str(rec), *sum((["--reference", r] for r in refs), []), "--out", str(mapped),
            "--cache-dir", str(out / "cache")]
    print(f"\n$ gazemap map {rec} --reference ... ({len(refs)} paintings) --out {mapped}", flush=True)
    if cli(step):
        return 2
    _accuracy(rec, mapped)
    annotations = out / "annotations.csv"
    truth = pd.read_csv(rec / "truth" / "gaze.csv", keep_default_na=False)
    first = pd.read_csv(rec / "scene_timestamps.csv")["timestamp"].iloc[0]
    truth_annotations(truth, first).to_csv(annotations, index=False, float_format="%.6f")
    mapped_gaze = pd.read_csv(mapped / "gaze.csv", keep_default_na=False)
    busiest = mapped_gaze.loc[mapped_gaze["status"] == "mapped", "reference"].mode().iloc[0]
    steps = [["analyze", str(mapped)],
             ["heatmap", str(mapped), "--reference", busiest, "--out", str(out / f"heatmap_{busiest}.png")],
             ["export", str(mapped)],
             ["export", str(mapped), "--format", "parquet"], ["video", str(mapped)],
             ["evaluate", str(mapped), "--annotations", str(annotations)], ["report", str(mapped)]]
    for step in steps:
        print(f"\n$ gazemap {' '.join(step)}", flush=True)
        if cli(step):
            return 2
    table = own_clock_table(rec, out / "other_tool" / "gaze.tsv")
    print(f"\nwrote {table}: the same gaze as another tool exports it (tab-separated, ms on a clock "
          "of its own, normalized coordinates); README's quick start maps it")
    print(f"\ndemo outputs are in {out.resolve()}: the recording with its truth in {rec.name}/; "
          f"the mapping in {mapped.name}/ (gaze.csv, fixations.csv, aoi_metrics.csv, report.html, "
          "scene_video.mp4, export/, one folder per reference with heatmaps, scanpath and "
          "reference view); annotations.csv is the truth written as hand annotations; "
          f"heatmap_{busiest}.png is the heatmap command's output (any number of mappings)")
    print(f"\nto open the recording in the workbench (a local web app):\n  .venv/bin/gazemap ui {out}"
          f"\nthen Open {rec.resolve()} in its Recordings list")
    return 0


if __name__ == "__main__":
    sys.exit(run(Path(sys.argv[1] if len(sys.argv) > 1 else "demo_out")))
