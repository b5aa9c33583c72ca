"""AOI hits against manual annotations: the thesis's table (chapter 4.2).

Annotations are intervals ``aoi,start,end`` during which the wearer looked at the AOI,
in seconds from the recording's first frame or, with ``frames=True``, as frame numbers
(both ends inclusive).  The unit of comparison is the video frame, as in the thesis,
or the gaze sample:

frame
    A frame of the mapped section is predicted positive for an AOI when the AOI is the
    most common among its confident samples (those whose nearest frame it is); it is
    annotated positive when its time lies in an interval of that AOI.
sample
    Each confident gaze sample of the section, by its own time.

Per AOI the units give TP, FP, FN, TN; ``overall`` sums them over AOIs (the thesis's
2586 frames x objects).  precision = TP/(TP+FP), recall = TP/(TP+FN), true negative
rate = TN/(TN+FP), balanced accuracy = (recall + TNR)/2, predicted positive condition
rate = (TP+FP)/(TP+FP+FN+TN).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .._io import read_table, text
from ..errors import ConsistencyError, FormatError
from ..mapping.result import MappingResult

__all__ = ["read_annotations", "check_annotations", "evaluate", "EVALUATION_COLUMNS"]

EVALUATION_COLUMNS = ["aoi", "tp", "fp", "fn", "tn", "precision", "recall", "true_negative_rate",
                      "balanced_accuracy", "predicted_positive_rate"]


def read_annotations(path: str | Path) -> pd.DataFrame:
    """An annotations CSV with columns ``aoi, start, end``."""
    path = Path(path)
    df = read_table(path, ["start", "end"])
    if "aoi" not in df.columns:
        raise FormatError("missing column aoi (expected aoi,start,end)", path)
    bad = ~(np.isfinite(df["start"]) & np.isfinite(df["end"]))
    if bad.any():
        raise FormatError(f"start or end is missing in data row {int(np.argmax(bad)) + 1}", path)
    rev = df["end"] < df["start"]
    if rev.any():
        raise FormatError(f"end before start in data row {int(np.argmax(rev)) + 1}", path)
    df["aoi"] = text(df["aoi"]).str.strip()
    if (df["aoi"] == "").any():
        raise FormatError(f"empty aoi name in data row {int(np.argmax(df['aoi'] == '')) + 1}", path)
    out = df[["aoi", "start", "end"]].copy()
    out.attrs["path"] = str(path)
    return out


def check_annotations(result: MappingResult, annotations: pd.DataFrame, frames: bool = False) -> list[str]:
    """Raise :class:`~gazemap.errors.ConsistencyError` where an annotation names an AOI
    the mapping does not have (a typo would score recall 0 without a word); return a
    warning for each annotation that lies outside the mapped section."""
    path = annotations.attrs.get("path")
    known = {a.name for a in result.aois}
    unknown = sorted(set(annotations["aoi"]) - known)
    if unknown:
        rows = [int(np.argmax(annotations["aoi"].to_numpy() == u)) + 1 for u in unknown]
        raise ConsistencyError(
            "unknown AOI(s) " + ", ".join(f"{u!r} (data row {r})" for u, r in zip(unknown, rows, strict=True))
            + f"; the mapping's AOIs are {', '.join(sorted(known))}", path)
    hom = next(iter(result.homographies.values()))
    t0 = float(result.run.get("first_frame_time", hom["timestamp"].iloc[0]))
    span = (hom["frame"].iloc[0], hom["frame"].iloc[-1]) if frames else (
        hom["timestamp"].iloc[0] - t0, hom["timestamp"].iloc[-1] - t0)
    unit = "frames" if frames else "s"
    out = []
    for k, (start, end) in enumerate(zip(annotations["start"], annotations["end"], strict=True)):
        if end < span[0] or start > span[1]:
            out.append(f"{path or 'annotations'}: data row {k + 1} ({start:g}..{end:g} {unit}) lies "
                       f"outside the mapped section ({span[0]:g}..{span[1]:g} {unit}) and counts nowhere")
    return out


def _units(result: MappingResult, unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame number or -1, time from the first frame, predicted AOI) per unit."""
    g = result.gaze
    t0 = float(result.run.get("first_frame_time", g["timestamp"].iloc[0]))
    ok = (g["status"] != "outside_video") & (g["confidence"] >= result.low_confidence)
    g = g[ok]
    if unit == "sample":
        return (g["frame"].to_numpy(), g["timestamp"].to_numpy() - t0,
                g["aoi"].to_numpy(dtype=object))
    hom = next(iter(result.homographies.values()))
    frames = hom["frame"].to_numpy()
    times = hom["timestamp"].to_numpy() - t0
    pred = np.full(len(frames), "", dtype=object)
    for f, grp in g.groupby("frame")["aoi"]:
        k = np.searchsorted(frames, f)
        if k < len(frames) and frames[k] == f:
            pred[k] = grp.mode().iloc[0]
    return frames, times, pred


def _ratio(a: float, b: float) -> float:
    return a / b if b else float("nan")


def _scores(name: str, pred: np.ndarray, truth: np.ndarray) -> dict[str, float | str]:
    tp, fp = int(np.sum(pred & truth)), int(np.sum(pred & ~truth))
    fn, tn = int(np.sum(~pred & truth)), int(np.sum(~pred & ~truth))
    return table_row(name, tp, fp, fn, tn)


def table_row(name: str, tp: int, fp: int, fn: int, tn: int) -> dict[str, float | str]:
    recall, tnr = _ratio(tp, tp + fn), _ratio(tn, tn + fp)
    return {"aoi": name, "tp": tp, "fp": fp, "fn": fn, "tn": tn,
            "precision": _ratio(tp, tp + fp), "recall": recall, "true_negative_rate": tnr,
            "balanced_accuracy": (recall + tnr) / 2,
            "predicted_positive_rate": _ratio(tp + fp, tp + fp + fn + tn)}


def evaluate(result: MappingResult, annotations: pd.DataFrame, unit: str = "frame",
             frames: bool = False) -> pd.DataFrame:
    """The evaluation table: one row per AOI (mapped or annotated) and ``overall``."""
    if unit not in ("frame", "sample"):
        raise ValueError(f"unit must be 'frame' or 'sample', not {unit!r}")
    check_annotations(result, annotations, frames)
    frame_no, times, pred = _units(result, unit)
    names = list(dict.fromkeys([a.name for a in result.aois] + list(annotations["aoi"])))
    rows = []
    for name in names:
        ann = annotations[annotations["aoi"] == name]
        key = frame_no if frames else times
        truth = np.zeros(len(key), bool)
        for start, end in zip(ann["start"], ann["end"], strict=True):
            truth |= (key >= start) & (key <= end)
        rows.append(_scores(name, pred == name, truth))
    table = pd.DataFrame(rows, columns=EVALUATION_COLUMNS)
    total = table[["tp", "fp", "fn", "tn"]].sum()
    overall = table_row("overall", *(int(total[c]) for c in ("tp", "fp", "fn", "tn")))
    return pd.concat([table, pd.DataFrame([overall])], ignore_index=True)
