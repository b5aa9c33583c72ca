"""What a study writes over all its recordings, in its output folder::

    recordings.csv        one row per recording: minutes of video, samples, share mapped,
                          shares per status; failed ones with their error
    aoi_metrics.csv       every recording's AOI metrics, a first column ``recording``
    heatmaps/<ref>.png    per reference, the gaze of every recording mapped onto it
    summary.json          recordings, minutes of video, share mapped, failures
    report.html           the study report (with ``report``): the tables, the heatmaps,
                          a link to each recording's report

Recordings are read one at a time (the heatmaps are summed as they come), so memory
does not grow with the study.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from .._io import read_table, text
from ..mapping import read_result
from ..mapping.result import STATUSES
from ..ownership import owned_file
from ..viz.heatmap import HeatmapConfig, render_heatmap, sample_density
from ..viz.report import REPORT_CSS, html_table, png_uri

__all__ = ["study_outputs", "recording_rows"]

COMMAND = "batch"


def recording_rows(out: Path, names: list[str], failures: dict[str, str],
                   minutes: dict[str, float]) -> pd.DataFrame:
    """One row per recording of the study (the mapped ones, then the failed ones)."""
    rows = []
    for name in names:
        gaze = read_table(Path(out) / name / "gaze.csv", ["timestamp"])
        gaze["status"] = text(gaze["status"])
        inside = gaze["status"] != "outside_video"
        n = max(1, int(inside.sum()))
        row = {"recording": name, "state": "mapped", "minutes": minutes.get(name, 0.0), "samples": len(gaze)}
        row.update({f"share_{s}": float((gaze["status"][inside] == s).sum()) / n
                    for s in STATUSES if s != "outside_video"})
        rows.append(row | {"error": ""})
    rows += [{"recording": name, "state": "failed", "error": error} for name, error in failures.items()]
    return pd.DataFrame(rows, columns=["recording", "state", "minutes", "samples",
                                       *[f"share_{s}" for s in STATUSES if s != "outside_video"], "error"])


def _metrics(out: Path, names: list[str]) -> pd.DataFrame:
    tables = []
    for name in names:
        df = pd.read_csv(Path(out) / name / "aoi_metrics.csv")
        df.insert(0, "recording", name)
        tables.append(df)
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(columns=["recording"])


def _heatmaps(out: Path, names: list[str]) -> dict[str, np.ndarray]:
    """Per reference name, the heatmap of every recording's samples on it; a reference
    whose image differs between recordings (another photo of one name) is left out."""
    totals: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    differing: set[str] = set()
    config = HeatmapConfig()
    for name in names:
        result = read_result(Path(out) / name)
        for ref in result.references:
            dens = sample_density(result.gaze, ref.name, ref.size, config.sigma(ref.size[0]))
            if ref.name not in totals:
                totals[ref.name] = (ref.image, dens)
            elif totals[ref.name][0].shape != ref.image.shape:
                differing.add(ref.name)
            else:
                totals[ref.name] = (totals[ref.name][0], totals[ref.name][1] + dens)
    return {n: render_heatmap(img, total, config) for n, (img, total) in sorted(totals.items())
            if n not in differing}


def study_outputs(out: Path, names: list[str], failures: dict[str, str], minutes: dict[str, float],
                  report: bool = True) -> list[Path]:
    """Write the study's tables, heatmaps, summary and report; the paths written."""
    out = Path(out)
    rows = recording_rows(out, names, failures, minutes)
    metrics = _metrics(out, names)
    maps = _heatmaps(out, names)
    written = []
    for fname, df in (("recordings.csv", rows), ("aoi_metrics.csv", metrics)):
        with owned_file(out / fname, COMMAND) as tmp:
            df.to_csv(tmp, index=False, float_format="%.6f")
        written.append(out / fname)
    for ref, img in maps.items():
        path = out / "heatmaps" / f"{ref}.png"
        with owned_file(path, COMMAND, ".part.png") as tmp:
            cv2.imwrite(str(tmp), img)
        written.append(path)
    mapped = rows[rows["state"] == "mapped"]
    summary = {"recordings": len(rows), "mapped": len(mapped), "failed": len(failures),
               "minutes_of_video": round(float(mapped["minutes"].sum()), 6),
               "share_mapped": {r: round(float(s), 6) for r, s in zip(mapped["recording"],
                                                                       mapped["share_mapped"], strict=True)},
               "failures": failures}
    with owned_file(out / "summary.json", COMMAND) as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
    written.append(out / "summary.json")
    if report:
        with owned_file(out / "report.html", COMMAND) as tmp:
            tmp.write_text(_report(rows, metrics, maps, summary), encoding="utf-8")
        written.append(out / "report.html")
    return written


def _report(rows: pd.DataFrame, metrics: pd.DataFrame, maps: dict[str, np.ndarray], summary: dict) -> str:
    links = {n: f"{n}/report.html" for n, state in zip(rows["recording"], rows["state"], strict=True)
             if state == "mapped"}
    table = html_table(rows, links)
    figures = "".join(f'<figure><img alt="{html.escape(n)} heatmap" src="{png_uri(img)}">'
                      f"<figcaption>{html.escape(n)}</figcaption></figure>" for n, img in maps.items())
    head = (f"<p>{summary['mapped']} of {summary['recordings']} recordings mapped, "
            f"{summary['minutes_of_video']:.1f} minutes of video; {summary['failed']} failed.</p>")
    sections = [("recordings", "Recordings", head + table), ("metrics", "AOI metrics", html_table(metrics)),
                ("heatmaps", "Heatmaps over all recordings", figures or "<p>none</p>")]
    body = "".join(f'<section id="{sid}"><h2>{title}</h2>{content}</section>'
                   for sid, title, content in sections)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>gazemap study report"
            f"</title><style>{REPORT_CSS}</style></head><body><h1>gazemap study report</h1>{body}"
            "</body></html>\n")
