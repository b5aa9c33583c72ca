"""A mapping folder as the page shows it: the summary, each reference's timeline, what
to draw over a scene frame, the fixations with their corrections, and heatmaps.

Folders are read through :func:`~gazemap.mapping.read_result`, so corrections made by
hand are applied; a folder's reading and analysis are kept until one of its files
changes.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from ..analysis import Analysis, analyze
from ..camera import CameraModel
from ..geometry import apply, image_corners, inverse
from ..mapping import MappingResult, read_result
from ..mapping.corrections import read_corrections, write_corrections

__all__ = ["analysis_of", "summary", "overlay", "fixations", "correct", "picture_png"]

_KEPT: dict[Path, tuple[float, MappingResult, Analysis]] = {}
_LOCK = threading.Lock()


def _stamp(folder: Path) -> float:
    files = [folder / n for n in ("run.json", "gaze.csv", "corrections.json")]
    return max((f.stat().st_mtime_ns for f in files if f.is_file()), default=0)


def analysis_of(folder: Path) -> tuple[MappingResult, Analysis]:
    """The mapping in ``folder`` (corrections applied) and its analysis."""
    folder = Path(folder)
    stamp = _stamp(folder)
    with _LOCK:
        kept = _KEPT.get(folder)
        if kept is not None and kept[0] == stamp:
            return kept[1], kept[2]
    result = read_result(folder)
    analysis = analyze(result)
    with _LOCK:
        _KEPT[folder] = (stamp, result, analysis)
    return result, analysis


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    clean = df.astype(object).where(pd.notna(df), None)
    return clean.to_dict(orient="records")


def summary(folder: Path) -> dict[str, Any]:
    """Counts per status, what came from the cache, each reference's per-frame status
    and inliers, the AOI metrics, and the gaze clock offset it was mapped with (a gaze
    table's; None for a recording folder)."""
    result, analysis = analysis_of(folder)
    run = result.run
    timeline = {name: {"frames": hom["frame"].astype(int).tolist(), "status": hom["status"].tolist(),
                       "inliers": hom["inliers"].astype(int).tolist()}
                for name, hom in result.homographies.items()}
    occluded = result.gaze.loc[result.gaze["status"] == "occluded", "frame"]
    return {"status_counts": run.get("status_counts", {}), "references": [r.name for r in result.references],
            "from_cache": run.get("reference_chunks_from_cache", 0), "corrections": run.get("corrections", 0),
            "frames_per_second": run.get("frames_per_second"), "timeline": timeline,
            "offset": (run.get("generic") or {}).get("offset"),
            "occluded_frames": sorted(set(occluded.astype(int).tolist())),
            "aoi_metrics": _records(analysis.aoi_metrics)}


def overlay(folder: Path, frame: int) -> dict[str, Any]:
    """What to draw over scene frame ``frame`` (raw scene pixels): each located
    reference's outline and AOIs, and the frame's gaze samples with their status and
    place on the reference."""
    result, _ = analysis_of(folder)
    camera = CameraModel.from_dict(result.run["camera"])
    p = np.asarray(result.run["undistorted_camera_matrix"], np.float64)
    refs = []
    for ref in result.references:
        hom = result.homographies[ref.name]
        row = hom[hom["frame"] == frame]
        if row.empty or row["status"].iloc[0] == "lost":
            continue
        h = row[[f"h{i}{j}" for i in range(3) for j in range(3)]].to_numpy(np.float64).reshape(3, 3)
        to_raw = _to_raw(camera, p, inverse(h))
        aois = [{"name": a.name, "outline": to_raw(_edge_points(a.corners))}
                for a in result.aois if a.reference == ref.name]
        refs.append({"name": ref.name, "status": row["status"].iloc[0],
                     "inliers": int(row["inliers"].iloc[0]),
                     "outline": to_raw(_edge_points(image_corners(ref.size))), "aois": aois})
    g, scene = result.gaze, result.scene_gaze
    assert scene is not None
    at = np.flatnonzero(g["frame"].to_numpy() == frame)
    samples = [{"x": _num(scene["x"].iloc[i]), "y": _num(scene["y"].iloc[i]), "status": g["status"].iloc[i],
                "reference": g["reference"].iloc[i], "ref_x": _num(g["ref_x"].iloc[i]),
                "ref_y": _num(g["ref_y"].iloc[i]), "aoi": g["aoi"].iloc[i]} for i in at]
    return {"frame": frame, "references": refs, "gaze": samples}


def _to_raw(camera: CameraModel, p: np.ndarray, frame_from_ref: np.ndarray):
    """Reference pixels -> raw scene pixels (rounded, as lists) in one frame."""
    def raw(points: np.ndarray) -> list[list[float]]:
        und = apply(frame_from_ref, np.asarray(points, np.float64))
        return np.round(camera.raw_from_undistorted(und, p), 2).tolist()
    return raw


def _edge_points(corners: np.ndarray, per_edge: int = 12) -> np.ndarray:
    """Points along a quadrilateral's edges: a straight edge bends in the raw fisheye frame."""
    c = np.asarray(corners, np.float64)
    s = np.linspace(0, 1, per_edge, endpoint=False)[:, None]
    return np.concatenate([c[k] + s * (c[(k + 1) % 4] - c[k]) for k in range(4)] + [c[:1]])


def _num(v: Any) -> float | None:
    return float(v) if pd.notna(v) else None


def fixations(folder: Path) -> list[dict[str, Any]]:
    """The fixations, each with its correction where one was made."""
    _, analysis = analysis_of(folder)
    made = {(round(c["onset"], 6), round(c["offset"], 6)): c for c in read_corrections(folder)}
    rows = _records(analysis.fixations)
    for row in rows:
        row["correction"] = made.get((round(row["onset"], 6), round(row["offset"], 6)))
    return rows


def correct(folder: Path, change: dict[str, Any]) -> list[dict[str, Any]]:
    """Add or replace the correction of one fixation (``onset``, ``offset`` and either
    ``reference``, ``x``, ``y``, or ``off_reference``, or ``accepted``: the mapping is
    right), or revert it (``revert``)."""
    from ..errors import ConfigError

    result, _ = analysis_of(folder)
    try:
        onset, offset = float(change["onset"]), float(change["offset"])
    except (KeyError, TypeError, ValueError):
        raise ConfigError("a correction needs the fixation's onset and offset") from None
    kept = [c for c in read_corrections(folder)
            if (round(c["onset"], 6), round(c["offset"], 6)) != (round(onset, 6), round(offset, 6))]
    if not change.get("revert"):
        if change.get("off_reference") or change.get("accepted"):
            which = "off_reference" if change.get("off_reference") else "accepted"
            kept.append({"onset": onset, "offset": offset, which: True})
        else:
            ref = next((r for r in result.references if r.name == change.get("reference")), None)
            if ref is None:
                raise ConfigError(f"the mapping has no reference named {change.get('reference')!r}")
            x, y = float(change["x"]), float(change["y"])
            if not (-0.5 <= x <= ref.size[0] - 0.5 and -0.5 <= y <= ref.size[1] - 0.5):
                raise ConfigError(f"({x:.1f}, {y:.1f}) is outside the reference {ref.name}")
            kept.append({"onset": onset, "offset": offset, "reference": ref.name, "x": x, "y": y})
    write_corrections(folder, kept)
    return kept


def picture_png(folder: Path, reference: str, kind: str) -> bytes:
    """The reference's heatmap of the samples (``heatmap``) or its scanpath (``scanpath``)."""
    from ..viz.heatmap import HeatmapConfig, render_heatmap, render_scanpath, sample_density

    result, analysis = analysis_of(folder)
    ref = next((r for r in result.references if r.name == reference), None)
    if ref is None or kind not in ("heatmap", "scanpath"):
        raise KeyError(reference if ref is None else kind)
    if kind == "scanpath":
        return cv2.imencode(".png", render_scanpath(ref.image, analysis.fixations, ref.name))[1].tobytes()
    config = HeatmapConfig()
    dens = sample_density(result.gaze, ref.name, ref.size, config.sigma(ref.size[0]))
    return cv2.imencode(".png", render_heatmap(ref.image, dens, config))[1].tobytes()
