"""Fixations on the scene-camera gaze, attached to the mapped references and AOIs.

Fixations are detected on the direction of gaze in the scene camera (degrees, from the
camera model) — the eye-in-head signal that Pupil Labs' and Tobii's detectors use —
and then take the AOI and reference position that most of their mapped samples have.
Without a camera model (model ``none``) directions are unknown and thresholds apply in
scene pixels instead (``*_px`` fields; by default the degree thresholds times
``px_per_degree``).

Two detectors:

``ivt`` (velocity threshold, Salvucci & Goldberg 2000; defaults of the Tobii I-VT
    filter, Olsen 2012): the velocity of each interval between consecutive valid
    samples, after a 3-sample moving median; intervals below ``velocity_deg_s`` join
    their samples into one fixation.  Fixations closer than ``merge_gap_s`` in time and
    ``merge_angle_deg`` in direction are merged; shorter than ``min_duration_s`` dropped.
``idt`` (dispersion threshold, Salvucci & Goldberg 2000): the window of at least
    ``idt_min_duration_s`` whose dispersion ``(max x - min x) + (max y - min y)`` stays
    within ``dispersion_deg``, grown while it does.

Samples below ``low_confidence`` or without a position are gaps; a gap longer than
``max_gap_s`` ends a fixation.  A fixation runs from its first sample's time (onset) to
its last sample's time (offset); ``duration = offset - onset`` (Pupil Labs' convention).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..camera import CameraModel
from ..errors import ConfigError
from ..recording import LOW_CONFIDENCE

__all__ = ["FixationConfig", "detect_fixations", "ivt", "idt", "FIXATION_COLUMNS"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
Spans = list[tuple[int, int]]
FIXATION_COLUMNS = ["fixation", "onset", "offset", "duration", "samples", "x", "y", "azimuth",
                    "elevation", "dispersion", "reference", "ref_x", "ref_y", "aoi", "aoi_x",
                    "aoi_y", "mapped_share"]


@dataclass(frozen=True)
class FixationConfig:
    """The settings of fixation detection (:func:`detect_fixations`), each with its unit and
    source."""
    method: str = "ivt"
    """``ivt`` (velocity) or ``idt`` (dispersion)."""
    velocity_deg_s: float = 30.0
    """I-VT: intervals slower than this are fixation (deg/s; Tobii I-VT default)."""
    merge_gap_s: float = 0.075
    """I-VT: merge fixations separated by at most this long (s; Tobii default)."""
    merge_angle_deg: float = 0.5
    """I-VT: ... and at most this far apart (deg; Tobii default)."""
    min_duration_s: float = 0.060
    """I-VT: drop shorter fixations (s; Tobii default)."""
    dispersion_deg: float = 1.0
    """I-DT: largest dispersion of a fixation (deg; Salvucci & Goldberg 2000)."""
    idt_min_duration_s: float = 0.100
    """I-DT: shortest fixation (s; Salvucci & Goldberg 2000)."""
    max_gap_s: float = 0.075
    """A longer gap of invalid samples ends a fixation (s; Tobii's gap fill-in default)."""
    low_confidence: float | None = None
    """Samples below this confidence are gaps (0..1); None: the mapping's own threshold
    (``MapConfig.low_confidence``) where fixations are found for a mapping, else
    :data:`~gazemap.recording.LOW_CONFIDENCE`."""
    px_per_degree: float = 14.0
    """Without a camera model: pixels per degree for the default pixel thresholds
    (a 1280 px wide scene camera with a ~90 deg field of view)."""
    velocity_px_s: float | None = None
    """Without a camera model: I-VT threshold in px/s (default velocity_deg_s * px_per_degree)."""
    dispersion_px: float | None = None
    """Without a camera model: I-DT threshold in px (default dispersion_deg * px_per_degree)."""

    def __post_init__(self) -> None:
        if self.method not in ("ivt", "idt"):
            raise ConfigError(f"fixation method must be 'ivt' or 'idt', not {self.method!r}")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (for ``run.json``)."""
        return asdict(self)


# ------------------------------------------------------------------------ detectors
def _segments(t: Array, max_gap: float) -> Spans:
    """Runs of samples whose consecutive time steps stay within ``max_gap``."""
    if len(t) == 0:
        return []
    cuts = np.nonzero(np.diff(t) > max_gap)[0]
    starts = np.concatenate([[0], cuts + 1])
    stops = np.concatenate([cuts + 1, [len(t)]])
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def _median3(x: Array) -> Array:
    if len(x) < 3:
        return x.copy()
    padded = np.vstack([np.concatenate([x[:1], x[:-1]]), x, np.concatenate([x[1:], x[-1:]])])
    return np.median(padded, axis=0)


def _angle(a: Array, b: Array) -> Array:
    """Angle between rows of two (N, 2) arrays of (azimuth, elevation) in degrees; small
    angles, so the flat-plane distance scaled by cos(elevation) is exact enough."""
    el = np.radians((a[:, 1] + b[:, 1]) / 2)
    return np.hypot((a[:, 0] - b[:, 0]) * np.cos(el), a[:, 1] - b[:, 1])


def ivt(t: Array, pos: Array, cfg: FixationConfig, threshold: float) -> Spans:
    """Fixation sample spans ``[first, stop)`` by velocity; ``pos`` (N, 2) in the unit of
    ``threshold`` (deg or px per second)."""
    spans: Spans = []
    for a, b in _segments(t, cfg.max_gap_s):
        if b - a < 2:
            continue
        p = np.column_stack([_median3(pos[a:b, 0]), _median3(pos[a:b, 1])])
        speed = _angle(p[:-1], p[1:]) / np.maximum(np.diff(t[a:b]), 1e-9)
        slow = speed < threshold
        edges = np.diff(np.concatenate([[0], slow.astype(np.int8), [0]]))
        for s, e in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
            spans.append((a + int(s), a + int(e) + 1))
    return spans


def _merge(spans: Spans, t: Array, pos: Array, gap: float, angle: float) -> Spans:
    out: Spans = []
    for s in spans:
        if out:
            prev = out[-1]
            close = t[s[0]] - t[prev[1] - 1] <= gap
            a = pos[prev[0]:prev[1]].mean(axis=0, keepdims=True)
            b = pos[s[0]:s[1]].mean(axis=0, keepdims=True)
            if close and float(_angle(a, b)[0]) <= angle:
                out[-1] = (prev[0], s[1])
                continue
        out.append(s)
    return out


def _dispersion(p: Array) -> float:
    return float(np.ptp(p[:, 0]) + np.ptp(p[:, 1]))


def idt(t: Array, pos: Array, cfg: FixationConfig, threshold: float) -> Spans:
    """Fixation sample spans ``[first, stop)`` by dispersion (Salvucci & Goldberg)."""
    spans: Spans = []
    for a, b in _segments(t, cfg.max_gap_s):
        i = a
        while i < b:
            j = int(np.searchsorted(t, t[i] + cfg.idt_min_duration_s - 1e-9, side="left"))
            if j >= b:
                break
            if _dispersion(pos[i:j + 1]) > threshold:
                i += 1
                continue
            while j + 1 < b and _dispersion(pos[i:j + 2]) <= threshold:
                j += 1
            spans.append((i, j + 1))
            i = j + 1
    return spans


# ------------------------------------------------------------------------ main entry
def _directions(camera: CameraModel | None, xy: Array) -> tuple[Array, bool]:
    """(azimuth, elevation) in degrees from the camera model, else the pixels."""
    if camera is None or camera.model == "none":
        return xy.copy(), False
    rays = camera.rays_from_raw(xy)
    az = np.degrees(np.arctan2(rays[:, 0], rays[:, 2]))
    el = np.degrees(np.arctan2(-rays[:, 1], np.hypot(rays[:, 0], rays[:, 2])))
    return np.column_stack([az, el]), True


def detect_fixations(scene_gaze: pd.DataFrame, camera: CameraModel | None,
                     mapped: pd.DataFrame | None = None,
                     config: FixationConfig = FixationConfig()) -> pd.DataFrame:
    """Fixations of ``scene_gaze`` (timestamp, x, y, confidence; raw scene pixels).

    With ``mapped`` (the gaze table of a mapping, row-aligned with ``scene_gaze``) each
    fixation gets the reference, reference position and AOI most of its mapped samples
    have.  Columns: :data:`FIXATION_COLUMNS`; angles in degrees (NaN without a camera
    model), dispersion in degrees or pixels, times in the input's seconds.
    """
    t = scene_gaze["timestamp"].to_numpy(np.float64)
    xy = scene_gaze[["x", "y"]].to_numpy(np.float64)
    conf = scene_gaze["confidence"].to_numpy(np.float64)
    dirs, angular = _directions(camera, xy)
    low = LOW_CONFIDENCE if config.low_confidence is None else config.low_confidence
    valid = np.nonzero((conf >= low) & np.isfinite(dirs).all(axis=1))[0]
    tv, pv = t[valid], dirs[valid]
    if config.method == "ivt":
        thr = config.velocity_deg_s if angular else (
            config.velocity_px_s or config.velocity_deg_s * config.px_per_degree)
        merge = config.merge_angle_deg if angular else config.merge_angle_deg * config.px_per_degree
        spans = _merge(ivt(tv, pv, config, thr), tv, pv, config.merge_gap_s, merge)
        spans = [s for s in spans if tv[s[1] - 1] - tv[s[0]] >= config.min_duration_s - 1e-9]
    else:
        thr = config.dispersion_deg if angular else (
            config.dispersion_px or config.dispersion_deg * config.px_per_degree)
        spans = idt(tv, pv, config, thr)
    rows = [_row(k, valid[a:b], t, xy, dirs, angular, mapped) for k, (a, b) in enumerate(spans)]
    return pd.DataFrame(rows, columns=FIXATION_COLUMNS)


def _row(k: int, idx: NDArray[np.intp], t: Array, xy: Array, dirs: Array, angular: bool,
         mapped: pd.DataFrame | None) -> dict[str, Any]:
    d = dirs[idx]
    row: dict[str, Any] = {
        "fixation": k + 1, "onset": t[idx[0]], "offset": t[idx[-1]],
        "duration": t[idx[-1]] - t[idx[0]], "samples": len(idx),
        "x": xy[idx, 0].mean(), "y": xy[idx, 1].mean(),
        "azimuth": d[:, 0].mean() if angular else np.nan,
        "elevation": d[:, 1].mean() if angular else np.nan,
        "dispersion": _dispersion(d),
    }
    row.update(_on_reference(idx, mapped))
    return row


def _on_reference(idx: NDArray[np.intp], mapped: pd.DataFrame | None) -> dict[str, Any]:
    none = {"reference": "", "ref_x": np.nan, "ref_y": np.nan, "aoi": "", "aoi_x": np.nan,
            "aoi_y": np.nan, "mapped_share": 0.0}
    if mapped is None:
        return none
    rows = mapped.iloc[idx]
    on = rows[rows["status"] == "mapped"]
    if on.empty:
        return none
    ref = on["reference"].mode().iloc[0]
    on_ref = on[on["reference"] == ref]
    aoi = on["aoi"].mode().iloc[0]
    in_aoi = on[on["aoi"] == aoi]
    return {"reference": ref, "ref_x": on_ref["ref_x"].median(), "ref_y": on_ref["ref_y"].median(),
            "aoi": aoi, "aoi_x": in_aoi["aoi_x"].median() if aoi else np.nan,
            "aoi_y": in_aoi["aoi_y"].median() if aoi else np.nan,
            "mapped_share": len(on) / len(rows)}
