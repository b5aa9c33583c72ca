"""Write a :class:`~gazemap.mapping.engine.MappingResult` as an output folder, and read
one back.

::

    gaze.csv                      one row per input gaze sample, in input order
    scene_gaze.csv                the input gaze: timestamp, x, y (raw scene pixels), confidence
    aoi_hits.csv                  every AOI's hits: sample (row of gaze.csv), timestamp, aoi,
                                  reference, aoi_x, aoi_y (nested AOIs each get theirs)
    <reference>/gaze.csv          timestamp, frame, visible, x, y (reference pixels)
    <reference>/homographies.csv  frame, timestamp, status, inliers, h00..h22
                                  (undistorted scene pixels -> reference pixels)
    <reference>/reference.png     the reference image
    <reference>/planes.csv        keyframe mode: plane, then the columns of homographies.csv,
                                  for each plane (ROI) of the keyframe
    aois.json                     the AOIs used, in reference pixels (``"space": "reference"``;
                                  keyframe mode: undistorted keyframe pixels)
    run.json                      parameters, versions, timings, counts per status, camera
    corrections.json              fixations corrected by hand, applied as the folder is read
                                  (:mod:`~gazemap.mapping.corrections`); not written by map

Every table has ``timestamp`` (the recording's own clock) followed by ``t`` (seconds from
its first scene frame); ``run.json``'s ``time`` says so (:data:`~gazemap.mapping.clock.CLOCK_NOTE`).

The folder is written under a temporary name and renamed when complete; into an
earlier output only these files are replaced, and a folder holding files gazemap did not
write is refused unless ``force`` (:mod:`gazemap.ownership`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from .._io import read_json, read_table, text
from ..errors import FormatError, MissingFileError
from ..ownership import owned_dir
from ..references import Reference
from .aoi import AOI, HIT_COLUMNS
from .clock import with_t
from .corrections import apply_corrections, read_corrections
from .result import MappingResult

__all__ = ["write_result", "read_result", "planned_files"]

GAZE_COLUMNS = ["timestamp", "frame", "status", "aoi", "aoi_x", "aoi_y", "reference", "ref_x",
                "ref_y", "confidence"]


def planned_files(references: Iterable[str]) -> list[str]:
    """The files (relative paths) a mapping onto ``references`` writes, but planes.csv."""
    return ["gaze.csv", "scene_gaze.csv", "aoi_hits.csv", "aois.json", "run.json"] + [
        f"{r}/{n}" for r in references for n in ("gaze.csv", "homographies.csv", "reference.png")]


def write_result(result: MappingResult, out: Path, force: bool = False,
                 protect: Iterable[Path] = ()) -> Path:
    """Write ``result`` as the folder ``out``.  ``protect``: the job's input files, never
    overwritten; ``force``: write into a folder that holds files gazemap did not write
    (they are kept)."""
    out = Path(out)
    t = time.perf_counter()
    t0 = float(result.run.get("first_frame_time", 0.0))

    def table(df: pd.DataFrame, path: Path, fmt: str = "%.6f") -> None:
        with_t(df, t0).to_csv(path, index=False, float_format=fmt)

    with owned_dir(out, "map", force, protect) as tmp:
        table(result.gaze, tmp / "gaze.csv")
        if result.scene_gaze is not None:
            table(result.scene_gaze, tmp / "scene_gaze.csv")
        for ref in result.references:
            folder = tmp / ref.name
            folder.mkdir()
            table(result.per_reference[ref.name], folder / "gaze.csv")
            table(result.homographies[ref.name], folder / "homographies.csv", "%.10g")
            cv2.imwrite(str(folder / "reference.png"), ref.image)
            if ref.name in result.planes:
                table(result.planes[ref.name], folder / "planes.csv", "%.10g")
        table(result.hits(), tmp / "aoi_hits.csv")
        aois = {"space": "reference", "aois": [
            {"name": a.name, "reference": a.reference, "corners": a.corners.tolist(),
             **({"dynamic": True} if a.dynamic else {})} for a in result.aois]}
        (tmp / "aois.json").write_text(json.dumps(aois, indent=2) + "\n")
        run = dict(result.run)
        if "timings" in run:  # a batch keeps its timings apart, so that outputs repeat exactly
            run["timings"] = {**run["timings"], "write_s": time.perf_counter() - t}
        (tmp / "run.json").write_text(json.dumps(run, indent=2, default=str) + "\n")
    return out


def _json(path: Path) -> dict:
    if not path.is_file():
        raise MissingFileError("file not found (is this a gazemap map output folder?)", path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise FormatError("expected a JSON object", path)
    return data


def _read(path: Path, required: list[str]) -> pd.DataFrame:
    """A table of the folder without its ``t`` (derived from ``timestamp`` as written)."""
    return read_table(path, required).drop(columns=["t"], errors="ignore")


def _gaze_table(path: Path) -> pd.DataFrame:
    df = read_table(path, ["timestamp", "frame", "aoi_x", "aoi_y", "ref_x", "ref_y", "confidence"])
    missing = [c for c in GAZE_COLUMNS if c not in df.columns]
    if missing:
        raise FormatError(f"missing column(s) {', '.join(missing)}", path)
    for col in ("status", "aoi", "reference"):
        df[col] = text(df[col])
    return df[GAZE_COLUMNS]


def read_result(out: str | Path) -> MappingResult:
    """Read a mapping output folder written by :func:`write_result`."""
    out = Path(out)
    if not out.is_dir():
        raise MissingFileError("mapping output folder not found", out)
    run = _json(out / "run.json")
    gaze = _gaze_table(out / "gaze.csv")
    scene = _read(out / "scene_gaze.csv", ["timestamp", "x", "y", "confidence"])
    if len(scene) != len(gaze):
        raise FormatError(f"has {len(scene)} rows but gaze.csv has {len(gaze)}", out / "scene_gaze.csv")
    refs, per_ref, homs, planes = [], {}, {}, {}
    for name in run.get("references", []):
        folder = out / name
        image = cv2.imread(str(folder / "reference.png"), cv2.IMREAD_COLOR)
        if image is None:
            raise MissingFileError("reference image missing or unreadable", folder / "reference.png")
        refs.append(Reference(name, image, None, folder / "reference.png"))
        per_ref[name] = _read(folder / "gaze.csv", ["timestamp", "frame", "visible", "x", "y"])
        homs[name] = _read(folder / "homographies.csv", ["frame", "timestamp", "inliers"])
        homs[name]["status"] = homs[name]["status"].astype(str)
        if (folder / "planes.csv").is_file():
            planes[name] = _read(folder / "planes.csv", ["frame", "timestamp", "inliers"])
            for col in ("plane", "status"):
                planes[name][col] = text(planes[name][col])
            homs[name]["plane"] = text(homs[name]["plane"])
    aoi_data = _json(out / "aois.json").get("aois", [])
    try:
        aois = [AOI(a["name"], a["reference"], np.asarray(a["corners"], np.float64),
                    bool(a.get("dynamic", False))) for a in aoi_data]
    except (KeyError, TypeError, ValueError) as exc:
        raise FormatError(f"bad AOI entry ({exc})", out / "aois.json") from None
    hits = None
    if (out / "aoi_hits.csv").is_file():
        hits = _read(out / "aoi_hits.csv", ["sample", "timestamp", "aoi_x", "aoi_y"])
        for col in ("aoi", "reference"):
            hits[col] = text(hits[col])
        hits["sample"] = hits["sample"].astype(np.int64)
        hits = hits[HIT_COLUMNS]
    corrections = read_corrections(out)
    if corrections:  # made by hand (the workbench): the hits follow the corrected gaze
        gaze, hits = apply_corrections(gaze, aois, corrections), None
        run["corrections"] = len(corrections)
    return MappingResult(gaze, per_ref, homs, refs, aois, run, scene, planes, hits)
