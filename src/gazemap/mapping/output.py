"""Write a :class:`~gazemap.mapping.engine.MappingResult` as an output folder.

::

    gaze.csv                      one row per input gaze sample, in input order
    <reference>/gaze.csv          timestamp, frame, visible, x, y (reference pixels)
    <reference>/homographies.csv  frame, timestamp, status, inliers, h00..h22
                                  (undistorted scene pixels -> reference pixels)
    <reference>/reference.png     the reference image (keyframe mode)
    aois.json                     the AOIs used, in reference pixels
    run.json                      parameters, versions, timings, counts per status

The folder is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from .._io import atomic_dir
from .engine import MappingResult

__all__ = ["write_result"]


def write_result(result: MappingResult, out: Path, reference_images: bool = False) -> Path:
    out = Path(out)
    with atomic_dir(out) as tmp:
        result.gaze.to_csv(tmp / "gaze.csv", index=False, float_format="%.6f")
        for ref in result.references:
            folder = tmp / ref.name
            folder.mkdir()
            result.per_reference[ref.name].to_csv(folder / "gaze.csv", index=False,
                                                  float_format="%.6f")
            result.homographies[ref.name].to_csv(folder / "homographies.csv", index=False,
                                                 float_format="%.10g")
            if reference_images:
                cv2.imwrite(str(folder / "reference.png"), ref.image)
        aois = {"aois": [{"name": a.name, "reference": a.reference,
                          "corners": a.corners.round(4).tolist()} for a in result.aois]}
        (tmp / "aois.json").write_text(json.dumps(aois, indent=2) + "\n")
        (tmp / "run.json").write_text(json.dumps(result.run, indent=2, default=str) + "\n")
    return out
