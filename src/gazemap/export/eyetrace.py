"""The thesis's output: gaze on the reference for Eyetrace, in EyeRecToo's journal layout.

Eyetrace (Kübler et al. 2015) is closed source and publishes no import specification;
it reads EyeRecToo recordings, so this export follows EyeRecToo's ``JournalData.tsv``:
one header row of the 33 columns below, tab-separated, **every field followed by a
tab**, timestamps in milliseconds from the recording's first frame.  The ``field.*``
columns carry the gaze on the reference instead of the scene camera:

- ``<reference>.tsv``: ``field.gaze.x/y`` in reference pixels (origin top-left),
  ``field.width/height`` the reference's size;
- ``<reference>__<aoi>.tsv``: ``field.gaze.x/y`` in AOI coordinates (0..1 inside,
  the thesis's ROI-relative file), ``field.width/height`` 1.

``field.gaze.valid`` is 1 where the reference was located at the sample's time and its
confidence is at least 0.6; ``field.undistorted`` is 1 (reference coordinates are
undistorted).  Eye-camera columns are left empty: the mapping does not carry them.
Rows are the gaze samples of the mapped section, in input order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..mapping.result import MappingResult
from ..ownership import owned_file

__all__ = ["JOURNAL_COLUMNS", "eyetrace_tables", "write_eyetrace", "write_journal"]

_FIELD = ["timestamp", "gaze.x", "gaze.y", "gaze.z", "gaze.valid", "collectionMarker.id",
          "collectionMarker.x", "collectionMarker.y", "collectionMarker.z", "undistorted",
          "width", "height", "markers", "processingTime"]
_EYE = ["timestamp", "pupil.x", "pupil.y", "pupil.width", "pupil.height", "pupil.angle",
        "pupil.confidence", "pupil.valid", "processingTime"]
JOURNAL_COLUMNS = (["sync.timestamp"] + [f"field.{c}" for c in _FIELD]
                   + [f"left.{c}" for c in _EYE] + [f"right.{c}" for c in _EYE])


def _journal(t_ms: np.ndarray, x: np.ndarray, y: np.ndarray, valid: np.ndarray,
             size: tuple[float, float]) -> pd.DataFrame:
    df = pd.DataFrame({c: "" for c in JOURNAL_COLUMNS}, index=range(len(t_ms)))
    ts = [f"{v:.3f}" for v in t_ms]
    df["sync.timestamp"] = ts
    df["field.timestamp"] = ts
    df["field.gaze.x"] = [f"{v:.4f}" if np.isfinite(v) else "" for v in x]
    df["field.gaze.y"] = [f"{v:.4f}" if np.isfinite(v) else "" for v in y]
    df["field.gaze.valid"] = valid.astype(int).astype(str)
    df["field.collectionMarker.id"] = "-1"
    df["field.undistorted"] = "1"
    df["field.width"] = f"{size[0]:g}"
    df["field.height"] = f"{size[1]:g}"
    return df


def eyetrace_tables(result: MappingResult) -> dict[str, pd.DataFrame]:
    """File name -> journal table, one per reference and one per AOI."""
    g = result.gaze
    rows = (g["status"] != "outside_video").to_numpy()
    t0 = float(result.run.get("first_frame_time", g["timestamp"].iloc[0]))
    t_ms = (g["timestamp"].to_numpy()[rows] - t0) * 1000.0
    confident = g["confidence"].to_numpy()[rows] >= result.low_confidence
    out = {}
    for ref in result.references:
        per = result.per_reference[ref.name]
        x, y = per["x"].to_numpy()[rows], per["y"].to_numpy()[rows]
        located = np.isfinite(x) & np.isfinite(y)
        out[f"{ref.name}.tsv"] = _journal(t_ms, x, y, located & confident, ref.size)
        for a in (a for a in result.aois if a.reference == ref.name):
            uv = np.full((len(x), 2), np.nan)
            uv[located] = a.coords(np.column_stack([x, y])[located])
            out[f"{ref.name}__{a.name}.tsv"] = _journal(t_ms, uv[:, 0], uv[:, 1],
                                                       located & confident, (1, 1))
    return out


def write_journal(df: pd.DataFrame, path: Path) -> None:
    """Write a table in EyeRecToo's layout: every field, header included, ends with a tab."""
    lines = ["".join(f"{c}\t" for c in df.columns)]
    lines += ["".join(f"{v}\t" for v in row) for row in df.itertuples(index=False, name=None)]
    with owned_file(path, "export") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def write_eyetrace(result: MappingResult, folder: Path) -> list[Path]:
    """Write the Eyetrace journal tables of ``result`` (:func:`eyetrace_tables`) into
    ``folder``; returns the paths written."""
    paths = []
    for name, df in eyetrace_tables(result).items():
        path = Path(folder) / _safe(name)
        write_journal(df, path)
        paths.append(path)
    return paths


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)
