"""Accuracy of a mapping against a synthetic recording's truth.

Measures (samples with confidence >= 0.6 only):

``f1``, ``precision``, ``recall``
    AOI hits per sample: a hit is right when the predicted AOI is the painting the
    observed gaze ray truly lands on.
``located``
    Share of samples that truly land on a reference whose reference position was
    reported (the reference located at the sample's time).
``median_err_pct``, ``p95_err_pct``
    Location error of those samples, in percent of the reference's width.
``false_visible``
    Share of (sample, reference) pairs reported visible while none of the reference is
    in view.
``drift_ratio``
    Median error of the last fifth of the recording over that of the first fifth.
``drift_per_reference``
    The same ratio taken for each reference over its own located samples (at least 50),
    then the median over references: drift without the change of which paintings are in
    view (a walk sees its first paintings only in its first fifth).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from .._io import text

__all__ = ["score_mapping", "score_keyframe", "truth_annotations", "true_homographies"]


def _f1(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    tp = int(np.sum((pred == truth) & (truth != "")))
    fp = int(np.sum((pred != "") & (pred != truth)))
    fn = int(np.sum((truth != "") & (pred != truth)))
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0
    return {"f1": f1, "precision": precision, "recall": recall, "tp": tp, "fp": fp, "fn": fn}


def score_mapping(rec_dir: Path, gaze: pd.DataFrame, per_reference: dict[str, pd.DataFrame],
                  ref_widths: dict[str, int]) -> dict[str, Any]:
    """Score a mapping against a synthetic recording's truth: AOI F1 over confident samples,
    position errors on each reference (share of its width), and the located share of the
    samples in view; of the references in ``ref_widths`` only (those mapped: gaze on any
    other counts as on none)."""
    truth = pd.read_csv(rec_dir / "truth" / "gaze.csv", keep_default_na=False)
    t_ref_x = pd.to_numeric(truth["ref_x"], errors="coerce").to_numpy()
    t_ref_y = pd.to_numeric(truth["ref_y"], errors="coerce").to_numpy()
    frames = pd.read_csv(rec_dir / "truth" / "frames.csv")
    conf_ok = gaze["confidence"].to_numpy() >= 0.6
    t_aoi = truth["aoi"].to_numpy().astype(str)
    t_aoi = np.where(np.isin(t_aoi, list(ref_widths)), t_aoi, "")
    pred = text(gaze["aoi"]).to_numpy()
    out: dict[str, Any] = _f1(pred[conf_ok], t_aoi[conf_ok])
    errs, times, on_total, located, fv_num, fv_den = [], [], 0, 0, 0, 0
    t = gaze["timestamp"].to_numpy()
    for name, df in per_reference.items():
        if name not in ref_widths:
            continue
        on = conf_ok & (t_aoi == name)
        vis = df["visible"].to_numpy().astype(bool)
        on_total += int(on.sum())
        m = on & vis
        located += int(m.sum())
        dx = df["x"].to_numpy()[m] - t_ref_x[m]
        dy = df["y"].to_numpy()[m] - t_ref_y[m]
        errs.append(np.hypot(dx, dy) / ref_widths[name] * 100)
        times.append(t[m])
        view = frames[frames["reference"] == name].set_index("frame")["in_view_fraction"]
        fr = np.clip(df["frame"].to_numpy(), 0, view.index.max())
        none_in_view = view.reindex(fr).to_numpy() == 0
        fv_num += int(np.sum(none_in_view & vis))
        fv_den += int(np.sum(none_in_view))
    err = np.concatenate(errs) if errs else np.zeros(0)
    tt = np.concatenate(times) if times else np.zeros(0)
    out["located"] = located / on_total if on_total else float("nan")
    out["median_err_pct"] = float(np.median(err)) if err.size else float("nan")
    out["p95_err_pct"] = float(np.percentile(err, 95)) if err.size else float("nan")
    out["false_visible"] = fv_num / fv_den if fv_den else 0.0
    if err.size > 20:
        out["drift_ratio"] = _fifths_ratio(err, tt)
    ratios = [_fifths_ratio(e, ti) for e, ti in zip(errs, times, strict=True) if e.size >= 50]
    out["drift_per_reference"] = float(np.nanmedian(ratios)) if ratios else float("nan")
    return out


def _fifths_ratio(err: np.ndarray, t: np.ndarray) -> float:
    """Median of the latest fifth of ``err`` (by ``t``) over that of the earliest fifth."""
    order = np.argsort(t, kind="stable")
    k = max(1, len(order) // 5)
    first, last = np.median(err[order[:k]]), np.median(err[order[-k:]])
    return float(last / first) if first > 0 else float("nan")


def score_keyframe(rec_dir: Path, gaze: pd.DataFrame, aspect: dict[str, float]) -> dict[str, Any]:
    """Accuracy of a keyframe-mode mapping whose AOIs are the paintings of
    ``truth/keyframe_aois.json`` (``aspect``: painting height / width).

    AOI hits as in :func:`score_mapping`, counting only those paintings; the location
    error of correct hits is measured in AOI coordinates and given in % of the
    painting's width; ``located`` is the share of samples truly on those paintings
    that were mapped (not reported as not visible, occluded or outside the video).
    """
    truth = pd.read_csv(rec_dir / "truth" / "gaze.csv", keep_default_na=False)
    ok = gaze["confidence"].to_numpy() >= 0.6
    t_aoi = truth["aoi"].astype(str).to_numpy()
    t_aoi = np.where(np.isin(t_aoi, list(aspect)), t_aoi, "")
    pred = text(gaze["aoi"]).to_numpy()
    out: dict[str, Any] = _f1(pred[ok], t_aoi[ok])
    on = ok & (t_aoi != "")
    out["located"] = float(np.mean(gaze["status"].to_numpy()[on] == "mapped")) if on.any() else float("nan")
    hit = on & (pred == t_aoi)
    du = gaze["aoi_x"].to_numpy()[hit] - pd.to_numeric(truth["aoi_x"], errors="coerce").to_numpy()[hit]
    dv = gaze["aoi_y"].to_numpy()[hit] - pd.to_numeric(truth["aoi_y"], errors="coerce").to_numpy()[hit]
    ratio = np.array([aspect[n] for n in t_aoi[hit]])
    err = np.hypot(du, dv * ratio) * 100
    err = err[np.isfinite(err)]
    out["median_err_pct"] = float(np.median(err)) if err.size else float("nan")
    out["p95_err_pct"] = float(np.percentile(err, 95)) if err.size else float("nan")
    if err.size > 20:
        t = gaze["timestamp"].to_numpy()[hit][np.isfinite(np.hypot(du, dv))]
        out["drift_ratio"] = _fifths_ratio(err, t)
    return out


def truth_annotations(truth_gaze: pd.DataFrame, first_frame_time: float) -> pd.DataFrame:
    """What a careful annotator would write: ``aoi, start, end`` intervals (seconds from
    the first frame) of consecutive samples whose gaze ray truly lands on the AOI."""
    aoi = text(truth_gaze["aoi"]).to_numpy()
    t = truth_gaze["timestamp"].to_numpy(np.float64) - first_frame_time
    change = np.nonzero(aoi[1:] != aoi[:-1])[0] + 1
    starts, stops = np.concatenate([[0], change]), np.concatenate([change, [len(aoi)]])
    rows = [(aoi[a], t[a], t[b - 1]) for a, b in zip(starts, stops, strict=True) if aoi[a]]
    return pd.DataFrame(rows, columns=["aoi", "start", "end"])


def true_homographies(rec_dir: Path, p: np.ndarray) -> dict[str, np.ndarray]:
    """Each painting's true ``ref_from_undistorted`` (F, 3, 3) at every frame of a
    synthetic recording, for the undistorted view of camera matrix ``p``: from its world
    corners (``truth/scene.json``) seen with each frame's camera pose
    (``truth/poses.csv``); NaN where none of it is in view (``truth/frames.csv``) or a
    corner lies behind the camera.  What a registration without error would give."""
    scene = json.loads((rec_dir / "truth" / "scene.json").read_text())
    poses = pd.read_csv(rec_dir / "truth" / "poses.csv")
    poses = poses[poses["kind"] == "frame"]
    world_from_camera = poses[[f"r{i}{j}" for i in range(3) for j in range(3)]].to_numpy().reshape(-1, 3, 3)
    position = poses[["x", "y", "z"]].to_numpy()
    frames = pd.read_csv(rec_dir / "truth" / "frames.csv")
    n = len(poses)
    out = {}
    for painting in scene["paintings"]:
        name = painting["name"]
        w, h = painting["reference_size"]
        ref_corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        cam = (np.array(painting["corners_world"])[None] - position[:, None]) @ world_from_camera
        in_view = frames[frames["reference"] == name].set_index("frame")["in_view_fraction"]
        seen = (in_view.reindex(range(n)).fillna(0).to_numpy() > 0) & (cam[..., 2] > 0).all(axis=1)
        hs = np.full((n, 3, 3), np.nan)
        for k in np.nonzero(seen)[0]:
            und = cam[k, :, :2] / cam[k, :, 2:3] @ p[:2, :2].T + p[:2, 2]
            hs[k], _ = cv2.findHomography(und, ref_corners, 0)  # exact through 4 points, in float64
        out[name] = hs
    return out
