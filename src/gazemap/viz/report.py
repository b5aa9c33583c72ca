"""``gazemap report``: one self-contained HTML file about a mapping.

Sections (element ids): ``summary`` (recording, method, counts per status), ``quality``
(share of frames located and inliers per frame, per reference), ``metrics`` (the AOI
metrics table), ``timeline`` (AOI hits and statuses over time) and ``heatmaps``
(sample- and fixation-based heatmaps and the scanpath of each reference).  Images are
embedded as base64 PNG and charts drawn as inline SVG, so the file needs nothing else.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..analysis import Analysis
from ..mapping.result import MappingResult
from ..ownership import owned_file
from .heatmap import HeatmapConfig, fixation_density, render_heatmap, render_scanpath, sample_density

__all__ = ["report_html", "write_report", "html_table", "png_uri", "REPORT_CSS"]

_STATUS_FILL = {"mapped": "#2ca02c", "occluded": "#ff7f0e", "off_reference": "#ffd92f",
                "not_visible": "#d62728", "low_confidence": "#9e9e9e", "outside_video": "#e0e0e0"}
_PALETTE = ["#1f77b4", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]
REPORT_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1300px;color:#222}
table{border-collapse:collapse;font-size:.85em;width:100%}
td,th{border:1px solid #ccc;padding:.25em .4em;text-align:right}th{background:#f3f3f3;white-space:normal}
td:first-child,th:first-child{text-align:left}
figure{display:inline-block;margin:.5em}img{max-width:340px;border:1px solid #ccc}
.legend span{display:inline-block;margin-right:1em}.sw{width:.9em;height:.9em;display:inline-block;
margin-right:.3em;vertical-align:middle}"""


def png_uri(img: NDArray[np.uint8], max_side: int = 800) -> str:
    """``img`` as a PNG data URI, reduced to at most ``max_side`` px."""
    scale = min(1.0, max_side / max(img.shape[:2]))
    if scale < 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def html_table(df: pd.DataFrame, links: dict[str, str] | None = None) -> str:
    """``df`` as an HTML table; ``links``: a first-column value -> the address it links to."""
    # headers with spaces, not underscores, so that long ones wrap and every column shows
    head = "".join(f"<th>{html.escape(str(c).replace('_', ' '))}</th>" for c in df.columns)
    body = []
    links = links or {}
    for row in df.itertuples(index=False, name=None):
        cells = "".join(f'<td><a href="{html.escape(links[v])}">{_fmt(v)}</a></td>'
                        if k == 0 and isinstance(v, str) and v in links else f"<td>{_fmt(v)}</td>"
                        for k, v in enumerate(row))
        body.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _fmt(v: object) -> str:
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else f"{v:.3f}"
    return html.escape(str(v))


def _runs(labels: NDArray[np.object_]) -> list[tuple[int, int, object]]:
    """(first, stop, label) of runs of equal consecutive labels."""
    if len(labels) == 0:
        return []
    change = np.nonzero(labels[1:] != labels[:-1])[0] + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(labels)]])
    return [(int(a), int(b), labels[a]) for a, b in zip(starts, stops, strict=True)]


def _timeline(result: MappingResult) -> str:
    g = result.gaze[result.gaze["status"] != "outside_video"]
    if g.empty:
        return "<p>No samples in the mapped section.</p>"
    t = g["timestamp"].to_numpy() - float(result.run.get("first_frame_time", g["timestamp"].iloc[0]))
    span = max(float(t[-1]), 1e-9)  # the axis runs from the first frame (t = 0), as every output's t
    width, row_h, left = 1000, 18, 140
    names = [a.name for a in result.aois]
    hits = result.hits()
    inside = (result.gaze["status"] != "outside_video").to_numpy()
    rows: list[tuple[str, np.ndarray]] = [("status", g["status"].to_numpy(dtype=object))]
    for n in names:  # every AOI its own hits, nested ones too
        row = np.full(len(result.gaze), "", dtype=object)
        row[hits.loc[hits["aoi"] == n, "sample"].to_numpy(np.int64)] = n
        rows.append((n, row[inside]))
    parts = []
    for r, (label, values) in enumerate(rows):
        y = r * (row_h + 4)
        parts.append(f'<text x="0" y="{y + 13}" font-size="12">{html.escape(label)}</text>')
        colour = _PALETTE[(r - 1) % len(_PALETTE)]
        for a, b, v in _runs(values):
            if v == "":
                continue
            fill = _STATUS_FILL.get(str(v), "#000") if r == 0 else colour
            x0 = left + (width - left) * t[a] / span
            x1 = left + (width - left) * t[b - 1] / span
            parts.append(f'<rect class="run" x="{x0:.1f}" y="{y}" width="{max(x1 - x0, 0.8):.1f}" '
                         f'height="{row_h}" fill="{fill}"><title>{html.escape(str(v))}: '
                         f'{t[a]:.2f}-{t[b - 1]:.2f} s</title></rect>')
    height = len(rows) * (row_h + 4) + 16
    parts.append(f'<text x="{left}" y="{height - 2}" font-size="11">0 s (first frame)</text>'
                 f'<text x="{width - 40}" y="{height - 2}" font-size="11">{span:.1f} s</text>')
    legend = "".join(f'<span><i class="sw" style="background:{c}"></i>{s.replace("_", " ")}</span>'
                     for s, c in _STATUS_FILL.items())
    return (f'<svg viewBox="0 0 {width} {height}" width="100%" role="img">{"".join(parts)}</svg>'
            f'<div class="legend">{legend}</div>')


def _inlier_chart(hom: pd.DataFrame, t0: float) -> str:
    """Inliers per frame on the timeline's axis (seconds from the first frame, the same
    left margin), scaled to the most inliers of the section; lost frames drawn at 0."""
    width, height, left = 1000, 120, 140
    y = np.where(hom["status"].to_numpy() != "lost", hom["inliers"].to_numpy(np.float64), 0.0)
    t = hom["timestamp"].to_numpy(np.float64) - t0
    if len(y) == 0:
        return ""
    step = max(1, len(y) // 2000)
    y, t = y[::step], t[::step]
    top = max(float(y.max()), 1.0)
    span = max(float(t[-1]), 1e-9)
    xs = left + (width - left) * t / span
    pts = " ".join(f"{x:.1f},{height - 16 - (height - 24) * v / top:.1f}" for x, v in zip(xs, y, strict=True))
    return (f'<svg class="inliers" viewBox="0 0 {width} {height}" width="100%"><polyline fill="none" '
            f'stroke="#1f77b4" points="{pts}"/><text x="0" y="14" font-size="11">{top:.0f} inliers</text>'
            f'<text x="0" y="{height - 14}" font-size="11">0</text>'
            f'<text x="{left}" y="{height - 2}" font-size="11">{t[0]:.1f} s</text>'
            f'<text x="{width - 40}" y="{height - 2}" font-size="11">{span:.1f} s</text></svg>')


def _summary(result: MappingResult) -> str:
    run = result.run
    counts = run.get("status_counts", {})
    total = max(1, sum(counts.values()))
    items = [("recording", run.get("recording", "")), ("method", run.get("method", "")),
             ("frames", "{} to {}".format(*run.get("frames", ["?", "?"]))),
             ("gaze samples", len(result.gaze)), ("references", ", ".join(run.get("references", [])))]
    items += [(k.replace("_", " "), f"{v} ({v / total:.1%})") for k, v in counts.items()]
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>"
                   for k, v in items)
    return f"<table>{rows}</table>"


def _quality(result: MappingResult) -> str:
    parts = []
    for ref in result.references:
        hom = result.homographies[ref.name]
        found = hom["status"] != "lost"
        located = float(found.mean()) if len(hom) else 0.0
        median = float(hom.loc[found, "inliers"].median()) if found.any() else 0.0
        t0 = float(result.run.get("first_frame_time", hom["timestamp"].iloc[0] if len(hom) else 0.0))
        parts.append(f"<h3>{html.escape(ref.name)}</h3><p>located in {located:.1%} of frames; "
                     f"median inliers where located {median:.0f}</p>"
                     + (_inlier_chart(hom, t0) if located else ""))
        planes = result.run.get("planes", {}) if ref.name in result.planes else {}
        if planes:  # keyframe mode: where each ROI's plane was found
            table = pd.DataFrame({"plane": list(planes),
                                  "ROIs": [", ".join(v["aois"]) for v in planes.values()],
                                  "located in (share of frames)": [f"{v['share_of_frames_located']:.1%}"
                                                                   for v in planes.values()]})
            parts.append("<p>Each ROI's plane:</p>" + html_table(table))
    return "".join(parts)


def _heatmaps(result: MappingResult, analysis: Analysis, config: HeatmapConfig) -> str:
    parts = []
    for ref in result.references:
        sigma = config.sigma(ref.size[0])
        figs = [("samples", render_heatmap(ref.image, sample_density(result.gaze, ref.name, ref.size,
                                                                       sigma), config)),
                ("fixations", render_heatmap(ref.image, fixation_density(analysis.fixations, ref.name,
                                                                          ref.size, sigma), config)),
                ("scanpath", render_scanpath(ref.image, analysis.fixations, ref.name))]
        parts.append(f"<h3>{html.escape(ref.name)}</h3>" + "".join(
            f'<figure><img alt="{html.escape(ref.name)} {k}" src="{png_uri(img)}"><figcaption>{k}'
            f"</figcaption></figure>" for k, img in figs))
    return "".join(parts)


def report_html(result: MappingResult, analysis: Analysis,
                config: HeatmapConfig = HeatmapConfig()) -> str:
    """The report as one HTML page: summary, mapping quality, AOI metrics, the timeline,
    heatmaps and scanpaths."""
    sections = [("summary", "Summary", _summary(result)),
                ("quality", "Mapping quality", _quality(result)),
                ("metrics", "AOI metrics", html_table(analysis.aoi_metrics)),
                ("timeline", "Timeline of AOI hits and statuses", _timeline(result)),
                ("heatmaps", "Heatmaps and scanpaths", _heatmaps(result, analysis, config))]
    body = "".join(f'<section id="{sid}"><h2>{title}</h2>{content}</section>'
                   for sid, title, content in sections)
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>gazemap report"
            f"</title><style>{REPORT_CSS}</style></head><body><h1>gazemap report</h1>{body}</body></html>\n")


def write_report(result: MappingResult, analysis: Analysis, path: Path,
                 config: HeatmapConfig = HeatmapConfig()) -> Path:
    """Write the report (:func:`report_html`) to ``path``, through a temporary name."""
    with owned_file(Path(path), "report") as tmp:
        tmp.write_text(report_html(result, analysis, config), encoding="utf-8")
    return Path(path)
