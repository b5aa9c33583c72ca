"""Areas of interest: quadrilaterals on a reference, and coordinates relative to them.

AOI coordinates follow the thesis: the perspective transform from the AOI's corners
(top-left, top-right, bottom-right, bottom-left) to the unit square; (0, 0) is the
top-left corner, (1, 1) the bottom-right, and a point is inside when both are in
[0, 1].  For a whole-image AOI that is ``u = (x + 0.5) / width``.

AOIs may overlap or nest (a detail inside a painting).  Every AOI gets all of its hits
(:func:`hit_table`: one row per sample and AOI it lies in, written as ``aoi_hits.csv``),
and the one ``aoi`` of a sample in ``gaze.csv`` is the innermost of them: the smallest
in area, the first listed among equals (:func:`assign`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import ConfigError, FormatError, MissingFileError
from ..geometry import convex_in_order

__all__ = ["AOI", "whole_image_aoi", "load_aois", "unit_from_ref", "AOI_SPACES", "assign", "hit_table",
           "HIT_COLUMNS"]

HIT_COLUMNS = ["sample", "timestamp", "aoi", "reference", "aoi_x", "aoi_y"]

AOI_SPACES = ("reference", "raw")
"""What an AOIs file's corners are in: reference pixels, or raw scene-frame pixels."""

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it


def unit_from_ref(corners: Array) -> Array:
    """Homography from reference pixels to the AOI's unit square."""
    src = np.asarray(corners, np.float32).reshape(4, 2)
    dst = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    return cv2.getPerspectiveTransform(src, dst).astype(np.float64)


@dataclass(frozen=True)
class AOI:
    """An area of interest: a convex quadrilateral on reference ``reference``, corners in
    reference pixels (top left, top right, bottom right, bottom left)."""
    name: str
    reference: str
    corners: Array = field(repr=False)  # (4, 2) reference pixels, TL TR BR BL
    dynamic: bool = False
    """Its content changes (a screen playing a video): a sample on it is never called
    occluded, since its picture cannot be compared with the reference's."""

    def __post_init__(self) -> None:
        c = np.asarray(self.corners, np.float64).reshape(4, 2)
        object.__setattr__(self, "corners", c)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"AOI {self.name!r}: corners must be finite")
        if not convex_in_order(c):
            raise ValueError(f"AOI {self.name!r}: corners must form a convex quadrilateral "
                             "in the order top-left, top-right, bottom-right, bottom-left")

    @property
    def unit_from_ref(self) -> Array:
        """The homography from reference pixels to the AOI's unit square (0..1 along its top
        and left edges)."""
        return unit_from_ref(self.corners)

    def coords(self, ref_xy: Array) -> Array:
        """AOI coordinates (N, 2) of reference points (N, 2)."""
        pts = np.asarray(ref_xy, np.float64).reshape(-1, 2)
        h = self.unit_from_ref
        hom = np.column_stack([pts, np.ones(len(pts))]) @ h.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return hom[:, :2] / hom[:, 2:3]

    @staticmethod
    def inside(uv: Array) -> NDArray[np.bool_]:
        """Which of the points ``uv`` (AOI coordinates, N x 2) lie in the AOI (its unit square,
        edges included)."""
        with np.errstate(invalid="ignore"):
            return np.all((uv >= 0) & (uv <= 1), axis=1)

    @property
    def area(self) -> float:
        """Area in reference pixels (shoelace formula)."""
        x, y = self.corners[:, 0], self.corners[:, 1]
        return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2)

    def holds(self, other: AOI) -> bool:
        """Whether ``other`` lies inside this AOI (on the same reference)."""
        return other.reference == self.reference and bool(AOI.inside(self.coords(other.corners)).all())


def _hits(aois: list[AOI], ref_name: NDArray[Any], ref_xy: Array,
          eligible: NDArray[np.bool_]) -> list[tuple[NDArray[np.intp], Array]]:
    """Per AOI: the samples inside it and their AOI coordinates."""
    out = []
    for a in aois:
        idx = np.flatnonzero(eligible & (ref_name == a.reference))
        uv = a.coords(ref_xy[idx]) if idx.size else np.zeros((0, 2))
        hit = AOI.inside(uv)
        out.append((idx[hit], uv[hit]))
    return out


def assign(aois: list[AOI], ref_name: NDArray[Any], ref_xy: Array,
           eligible: NDArray[np.bool_]) -> tuple[NDArray[Any], Array]:
    """Each sample's AOI (the innermost it lies in; "" for none) and its coordinates in
    it, from the samples' reference names (N,) and positions (N, 2); only ``eligible``
    samples hit anything."""
    n = len(ref_name)
    name = np.full(n, "", dtype=object)
    uv_out = np.full((n, 2), np.nan)
    area = np.full(n, np.inf)
    for a, (idx, uv) in zip(aois, _hits(aois, ref_name, ref_xy, eligible), strict=True):
        smaller = a.area < area[idx]
        idx, uv = idx[smaller], uv[smaller]
        name[idx], uv_out[idx], area[idx] = a.name, uv, a.area
    return name, uv_out


def hit_table(aois: list[AOI], gaze: pd.DataFrame) -> pd.DataFrame:
    """Every AOI's hits in a mapping's gaze table: one row per mapped sample and AOI it
    lies in (``sample``: the row of ``gaze``), columns :data:`HIT_COLUMNS`, in sample
    order and the AOIs' order."""
    ref_name = gaze["reference"].to_numpy(dtype=object)
    ref_xy = gaze[["ref_x", "ref_y"]].to_numpy(np.float64)
    eligible = (gaze["status"] == "mapped").to_numpy()
    t = gaze["timestamp"].to_numpy(np.float64)
    parts = [pd.DataFrame({"sample": idx, "timestamp": t[idx], "aoi": a.name, "reference": a.reference,
                           "aoi_x": uv[:, 0], "aoi_y": uv[:, 1], "_order": k})
             for k, (a, (idx, uv)) in enumerate(zip(aois, _hits(aois, ref_name, ref_xy, eligible),
                                                    strict=True))]
    if not parts:
        return pd.DataFrame(columns=HIT_COLUMNS)
    table = pd.concat(parts, ignore_index=True).sort_values(["sample", "_order"], kind="stable")
    return table[HIT_COLUMNS].reset_index(drop=True)


def whole_image_aoi(name: str, width: int, height: int) -> AOI:
    """The AOI spanning a whole reference image (pixel edges at -0.5 and W-0.5)."""
    c = [[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5], [-0.5, height - 0.5]]
    return AOI(name, name, np.array(c))


def load_aois(path: str | Path, references: list[str]) -> list[dict[str, Any]]:
    """Read an AOIs file; entries come back as dicts with name, reference, corners and,
    where given, plane (keyframe mode: AOIs naming the same plane are registered as one)
    and ``dynamic`` (changing content, never called occluded: :class:`AOI`).

    ``reference`` may be left out when there is one reference.  Corners are checked
    here for shape.  Their space is the file's ``"space"`` (or an entry's own):
    ``"reference"``, pixels of the reference image (gazemap's outputs say so, keyframe
    mode's in undistorted keyframe pixels), or ``"raw"``, raw pixels of the scene frame (a
    keyframe's ROIs as clicked on the video); where neither is given it is the caller's
    (reference pixels with reference images, raw pixels with a keyframe).  Each entry
    comes back with its ``space`` where known.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("AOIs file not found", path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise FormatError("not valid JSON", path) from None
    items = data.get("aois") if isinstance(data, dict) else None
    if not isinstance(items, list) or not items:
        raise FormatError('expected {"aois": [{"name": ..., "corners": [[x, y] x 4]}]}', path)
    return [_aoi_entry(item, i, data.get("space"), references, path) for i, item in enumerate(items)]


def _aoi_entry(item: Any, i: int, space: str | None, references: list[str], path: Path) -> dict[str, Any]:
    """Entry ``i`` of an AOIs file, checked (``space``: the file's, for entries without
    their own)."""
    name = item.get("name") if isinstance(item, dict) else None
    corners = np.asarray(item.get("corners", []), dtype=np.float64) if name else None
    if not name or corners is None or corners.shape != (4, 2) or not np.isfinite(corners).all():
        raise FormatError(f"AOI {i + 1} needs a name and four [x, y] corners", path)
    ref = item.get("reference")
    if ref is None:
        if len(references) != 1:
            raise FormatError(f"AOI {name!r} must name its reference (one of "
                              f"{', '.join(references)})", path)
        ref = references[0]
    if ref not in references:
        raise FormatError(f"AOI {name!r} names unknown reference {ref!r}", path)
    if not convex_in_order(corners):
        raise FormatError(f"AOI {name!r}: corners must form a convex quadrilateral in the "
                          "order top-left, top-right, bottom-right, bottom-left", path)
    entry: dict[str, Any] = {"name": str(name), "reference": ref, "corners": corners}
    if not isinstance(item.get("dynamic", False), bool):
        raise FormatError(f"AOI {name!r}: dynamic must be true or false", path)
    if item.get("dynamic"):
        entry["dynamic"] = True
    where = item.get("space", space)
    if where is not None and where not in AOI_SPACES:
        raise FormatError(f"AOI {name!r}: space must be one of {', '.join(AOI_SPACES)}, "
                          f"not {where!r}", path)
    if where is not None:
        entry["space"] = where
    plane = item.get("plane")
    if plane is not None and (not isinstance(plane, str) or not plane):
        raise FormatError(f"AOI {name!r}: plane must be a name (text)", path)
    if plane is not None:
        entry["plane"] = plane
    return entry


def reference_aois(path: str | Path, references: list[str]) -> list[AOI]:
    """The AOIs of the file ``path`` on the reference images named ``references``;
    refused where they are given in raw scene-frame pixels (a keyframe's ROIs)."""
    entries = load_aois(path, references)
    if any(a.get("space") == "raw" for a in entries):
        raise ConfigError("holds AOIs in raw scene-frame pixels (a keyframe's): use them with "
                          "--keyframe (in a study, a recording's keyframe), or give corners on the "
                          "reference images", path)
    return [AOI(a["name"], a["reference"], a["corners"], a.get("dynamic", False)) for a in entries]
