"""Corrections made by hand: a fixation placed on a reference, or marked off every
reference, kept in the mapping folder's ``corrections.json``::

    {"corrections": [
      {"onset": 12.345, "offset": 12.61, "reference": "poster", "x": 410.5, "y": 220.0},
      {"onset": 20.100, "offset": 20.40, "off_reference": true},
      {"onset": 31.020, "offset": 31.30, "accepted": true}]}

``onset`` and ``offset`` are the fixation's first and last sample times on the
recording's clock (``fixations.csv``); ``x``, ``y`` are reference pixels.  A correction
applies to the samples of that span that have a usable gaze (not ``low_confidence``
nor ``outside_video``): placed, each is ``mapped`` at the point given and its AOI found
again; off, each is ``off_reference``.  :func:`~gazemap.mapping.output.read_result`
applies them, so every command that reads a mapping (``analyze``, ``export``,
``report``, ``evaluate``, ``video``) honours them.  Fixations are found in the scene
gaze, not in the mapping, so a correction keeps its fixation when the mapping is run
again, and the file, which ``map`` did not write, stays.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import read_json
from ..errors import FormatError
from ..ownership import owned_file
from .aoi import AOI, assign

__all__ = ["CORRECTIONS", "read_corrections", "write_corrections", "apply_corrections"]

CORRECTIONS = "corrections.json"


def read_corrections(folder: Path) -> list[dict[str, Any]]:
    """The corrections kept in ``folder`` (none where it has no file), checked."""
    path = Path(folder) / CORRECTIONS
    if not path.is_file():
        return []
    data = read_json(path)
    items = data.get("corrections") if isinstance(data, dict) else None
    if not isinstance(items, list):
        raise FormatError('expected {"corrections": [...]}', path)
    for k, c in enumerate(items):
        ok = isinstance(c, dict) and all(isinstance(c.get(f), int | float) for f in ("onset", "offset"))
        if ok and not (c.get("off_reference") or c.get("accepted")):
            ok = isinstance(c.get("reference"), str) and all(isinstance(c.get(f), int | float)
                                                             for f in ("x", "y"))
        if not ok:
            raise FormatError(f"correction {k + 1} needs onset, offset and reference, x, y "
                              "(or off_reference: true, or accepted: true)", path)
    return items


def write_corrections(folder: Path, items: list[dict[str, Any]]) -> Path:
    """Keep ``items`` as the corrections of the mapping in ``folder``, in time order."""
    path = Path(folder) / CORRECTIONS
    ordered = sorted(items, key=lambda c: (float(c["onset"]), float(c["offset"])))
    with owned_file(path, "correct") as tmp:
        tmp.write_text(json.dumps({"corrections": ordered}, indent=1) + "\n")
    return path


def apply_corrections(gaze: pd.DataFrame, aois: list[AOI], items: list[dict[str, Any]]) -> pd.DataFrame:
    """``gaze`` (a mapping's table) with ``items`` applied; the input is not changed."""
    if not items:
        return gaze
    out = gaze.copy()
    t = out["timestamp"].to_numpy(np.float64)
    usable = ~out["status"].isin(["low_confidence", "outside_video"]).to_numpy()
    touched = np.zeros(len(out), bool)
    for c in items:
        if c.get("accepted"):
            continue
        span = usable & (t >= float(c["onset"])) & (t <= float(c["offset"]))
        touched |= span
        if c.get("off_reference"):
            out.loc[span, ["status", "reference", "aoi"]] = ["off_reference", "", ""]
            out.loc[span, ["ref_x", "ref_y"]] = np.nan
        else:
            out.loc[span, ["status", "reference"]] = ["mapped", c["reference"]]
            out.loc[span, ["ref_x", "ref_y"]] = [float(c["x"]), float(c["y"])]
    idx = np.flatnonzero(touched)
    ref = out["reference"].to_numpy(dtype=object)[idx]
    xy = out[["ref_x", "ref_y"]].to_numpy(np.float64)[idx]
    name, uv = assign(aois, ref, xy, (out["status"].to_numpy(dtype=object)[idx] == "mapped"))
    out.loc[out.index[idx], "aoi"] = name
    out.loc[out.index[idx], ["aoi_x", "aoi_y"]] = uv
    return out
