"""AOI metrics per recording and AOI, as Pupil Cloud and Tobii Pro Lab report them.

Definitions (times in seconds; the section is the part of the recording that was
mapped, from its first frame):

visit
    A run of consecutive gaze samples that hit the AOI (every sample inside it, also
    where it lies inside a nested AOI too).  Samples of low confidence
    (blinks) for at most ``MetricsConfig.visit_gap_s`` do not end a visit; any other
    sample does (another AOI, off all AOIs, reference not located, occluded).  A visit
    lasts from its first hit to its last hit plus one sample interval (the median
    step of the gaze times), so ``n`` samples at rate ``r`` dwell ``n / r``.
``dwell_time``
    Sum of the visit durations (Tobii's "total visit duration").
``share_of_time``
    Dwell time over the section's duration.
``visits``, ``revisits``
    Number of visits; visits after the first.
``fixation_count``, ``total_fixation_duration``, ``mean_fixation_duration``
    Over fixations whose AOI (the AOI of most of their mapped samples) is this one or
    one that lies inside it.
``time_to_first_fixation``
    Onset of the first such fixation, from the section's start.
``first_fixation_duration``
    Its duration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["MetricsConfig", "visits", "aoi_metrics", "METRIC_COLUMNS"]

METRIC_COLUMNS = ["aoi", "reference", "dwell_time", "share_of_time", "visits", "revisits",
                  "fixation_count", "total_fixation_duration", "mean_fixation_duration",
                  "time_to_first_fixation", "first_fixation_duration"]


@dataclass(frozen=True)
class MetricsConfig:
    """The settings of the AOI metrics (:func:`aoi_metrics`)."""
    visit_gap_s: float = 0.1
    """Low-confidence samples (blinks) up to this long do not end a visit (s)."""


def _step(t: np.ndarray) -> float:
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.0


def visits(gaze: pd.DataFrame, aoi: str, config: MetricsConfig = MetricsConfig(),
           hit: np.ndarray | None = None) -> pd.DataFrame:
    """The visits of one AOI: ``start``, ``end``, ``duration`` (see module docs).
    ``hit``: which samples lie in the AOI (default: those whose ``aoi`` it is)."""
    t = gaze["timestamp"].to_numpy(np.float64)
    hit = (gaze["aoi"] == aoi).to_numpy() if hit is None else np.asarray(hit, bool)
    neutral = (gaze["status"] == "low_confidence").to_numpy()
    step = _step(t)
    out: list[tuple[float, float]] = []
    start = last = None
    for i in range(len(t)):
        if hit[i]:
            if start is None:
                start = i
            last = i
        elif start is not None and not (neutral[i] and t[i] - t[last] <= config.visit_gap_s):
            out.append((t[start], t[last] + step))
            start = None
    if start is not None:
        out.append((t[start], t[last] + step))
    df = pd.DataFrame(out, columns=["start", "end"])
    df["duration"] = df["end"] - df["start"]
    return df


def _section(gaze: pd.DataFrame, start: float | None) -> tuple[float, float]:
    inside = gaze[gaze["status"] != "outside_video"]["timestamp"].to_numpy(np.float64)
    if inside.size == 0:
        return 0.0, 0.0
    t0 = float(inside[0]) if start is None else start
    return t0, float(inside[-1]) + _step(inside) - t0


def aoi_metrics(gaze: pd.DataFrame, fixations: pd.DataFrame | None, aois: list[tuple[str, str]],
                section_start: float | None = None,
                config: MetricsConfig = MetricsConfig(), hits: pd.DataFrame | None = None,
                held: dict[str, set[str]] | None = None) -> pd.DataFrame:
    """One row per AOI (``aois`` as (name, reference) pairs); columns :data:`METRIC_COLUMNS`.

    ``hits`` (:func:`~gazemap.mapping.aoi.hit_table`) gives each AOI all samples inside
    it, where nested AOIs overlap; without it a sample hits only its ``aoi``.  ``held``:
    per AOI the AOIs inside it, whose fixations are its too (a fixation's ``aoi`` is the
    innermost)."""
    t0, length = _section(gaze, section_start)
    rows = []
    none = pd.DataFrame({"onset": [], "duration": []})  # no fixations given
    for name, ref in aois:
        hit = None
        if hits is not None:
            hit = np.zeros(len(gaze), bool)
            hit[hits.loc[hits["aoi"] == name, "sample"].to_numpy(np.int64)] = True
        v = visits(gaze, name, config, hit)
        mine = {name} | (held or {}).get(name, set())
        fx = fixations[fixations["aoi"].isin(mine)] if fixations is not None else none
        n_fix = len(fx)
        first = fx.iloc[0] if n_fix else None
        rows.append({
            "aoi": name, "reference": ref,
            "dwell_time": float(v["duration"].sum()),
            "share_of_time": float(v["duration"].sum() / length) if length > 0 else np.nan,
            "visits": len(v), "revisits": max(len(v) - 1, 0),
            "fixation_count": n_fix,
            "total_fixation_duration": float(fx["duration"].sum()) if n_fix else 0.0,
            "mean_fixation_duration": float(fx["duration"].mean()) if n_fix else np.nan,
            "time_to_first_fixation": np.nan if first is None else float(first["onset"] - t0),
            "first_fixation_duration": np.nan if first is None else float(first["duration"]),
        })
    return pd.DataFrame(rows, columns=METRIC_COLUMNS)
