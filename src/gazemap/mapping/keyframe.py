"""Keyframe mode, the thesis's workflow: gaze mapped onto the undistorted frame N, whose
ROIs a user clicked on the raw video.

A keyframe shows a 3-D scene; one homography from it fits a single plane, and only near
the keyframe's standpoint.  So each ROI is a plane of its own: a reference made of the
keyframe restricted to the ROI and a thin margin (its own border), registered and
tracked like any reference.  An ROI that lies inside another (a detail of a painting)
shares that one's plane, as do ROIs that name the same plane.  The planes' results are merged back
into one reference named ``keyframe_<N>``: a gaze sample takes the position of the plane
whose region it falls on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import ConfigError
from ..recording import Recording
from ..references import Reference, keyframe_reference
from .aoi import AOI, whole_image_aoi
from .config import MapConfig
from .engine import map_recording
from .jobs import Progress
from .result import MappingResult

__all__ = ["KeyframePlanes", "keyframe_aois", "keyframe_planes", "map_keyframe", "merge_planes"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it


@dataclass(frozen=True)
class KeyframePlanes:
    """The keyframe, its ROIs (undistorted keyframe pixels) and the plane references."""

    frame: int
    key: Reference
    aois: list[AOI]
    planes: list[Reference]
    plane_of: list[int]
    """Plane index of each AOI."""
    regions: list[Array]
    """(K, 2) corners of each plane's region, keyframe pixels."""
    plane_names: list[str]
    """The plane's name where the AOIs give one, else its outermost AOI's."""

    def plane_aois(self) -> list[AOI]:
        """The AOIs on their planes' references."""
        return [AOI(a.name, self.planes[k].name, a.corners, a.dynamic)
                for a, k in zip(self.aois, self.plane_of, strict=True)]


def keyframe_aois(rec: Recording, frame: int, raw_aois: list[dict[str, Any]] | None,
                  config: MapConfig = MapConfig()) -> tuple[Reference, list[AOI]]:
    """The undistorted keyframe as the reference and the AOI corners clicked on the raw
    keyframe undistorted into it (the whole keyframe as one AOI without any).  AOIs whose
    ``space`` is ``"reference"`` (a mapping's own aois.json) are in undistorted keyframe
    pixels already."""
    p = rec.camera.undistorted_camera_matrix(config.balance)
    key = keyframe_reference(rec, frame, p)
    aois = []
    for a in raw_aois or []:
        corners: Array = np.asarray(a["corners"], np.float64)
        if a.get("space") != "reference":
            corners = rec.camera.undistorted_from_raw(corners, p)
        if not np.isfinite(corners).all():
            raise ConfigError(f"AOI {a['name']!r} has corners outside the lens model's range")
        aois.append(AOI(a["name"], key.name, corners, bool(a.get("dynamic", False))))
    return key, aois or [whole_image_aoi(key.name, *key.size)]


def keyframe_planes(rec: Recording, frame: int, raw_aois: list[dict[str, Any]] | None,
                    config: MapConfig = MapConfig()) -> KeyframePlanes:
    """:func:`keyframe_aois` and the plane references: one per AOI that no other holds,
    shared by the AOIs inside it; AOIs that name the same ``plane`` share one."""
    key, aois = keyframe_aois(rec, frame, raw_aois, config)
    assert key.mask is not None
    if not raw_aois:  # the whole keyframe is one AOI, on one plane
        return KeyframePlanes(frame, key, aois, [Reference(f"{key.name}.plane0", key.image, key.mask)],
                              [0], [aois[0].corners], [key.name])
    tops = [_top(aois, i) for i in range(len(aois))]
    labels = [raw_aois[i].get("plane") or raw_aois[t].get("plane") or aois[t].name
              for i, t in enumerate(tops)]
    order = list(dict.fromkeys(labels))
    planes, regions = [], []
    for k, label in enumerate(order):
        grown = [_grown(a.corners, config.keyframe_margin) for a, lab in zip(aois, labels, strict=True)
                 if lab == label]
        mask: NDArray[np.uint8] = np.zeros(key.image.shape[:2], np.uint8)
        for quad in grown:
            cv2.fillConvexPoly(mask, np.round(quad).astype(np.int32), 255)
        mask[key.mask == 0] = 0
        if not mask.any():
            raise ConfigError(f"plane {label!r} lies outside the undistorted keyframe")
        planes.append(Reference(f"{key.name}.plane{k}", key.image, mask))
        regions.append(np.vstack(grown))
    return KeyframePlanes(frame, key, aois, planes, [order.index(lab) for lab in labels], regions, order)


def _top(aois: list[AOI], i: int) -> int:
    """The largest AOI that holds every corner of AOI ``i`` (``i`` itself if none)."""
    best, best_area = i, _area(aois[i].corners)
    for j, a in enumerate(aois):
        if j != i and _area(a.corners) > best_area and AOI.inside(a.coords(aois[i].corners)).all():
            best, best_area = j, _area(a.corners)
    return best


def _area(c: Array) -> float:
    return float(cv2.contourArea(c.astype(np.float32)))


def _grown(corners: Array, margin: float) -> Array:
    """The quadrilateral grown about its centre by ``margin`` of its size."""
    centre = corners.mean(axis=0)
    return (corners - centre) * (1 + 2 * margin) + centre


def map_keyframe(
    recording: Recording,
    frame: int,
    aois: list[dict[str, Any]] | None = None,
    *,
    config: MapConfig = MapConfig(),
    frames: tuple[int, int] | None = None,
    cache_dir: Path | None = None,
    progress: Progress | None = None,
    cancel: Callable[[], bool] | None = None,
) -> MappingResult:
    """Map every gaze sample onto the undistorted keyframe ``frame`` and the ROIs clicked
    on it (``aois``: dicts with name and corners in raw scene pixels of that frame)."""
    kp = keyframe_planes(recording, frame, aois, config)
    config = replace(config, tracker=config.tracker.settled(keyframe=True))
    result = map_recording(recording, kp.planes, kp.plane_aois(), config=config, frames=frames,
                           cache_dir=cache_dir, progress=progress, cancel=cancel)
    return merge_planes(result, kp)


def merge_planes(result: MappingResult, kp: KeyframePlanes) -> MappingResult:
    """One reference, the keyframe, from the results of its planes."""
    names = [p.name for p in kp.planes]
    key = kp.key.name
    gaze = result.gaze.copy()
    plane_idx = pd.Index(names).get_indexer(gaze["reference"].to_numpy())  # -1: none
    gaze["reference"] = np.where(plane_idx >= 0, key, gaze["reference"].to_numpy())
    per_ref = _merged_positions(result, kp, plane_idx)
    homs = _merged_homographies(result, kp, plane_idx, gaze["frame"].to_numpy())
    planes = pd.concat([result.homographies[n].assign(plane=kp.plane_names[k])
                        for k, n in enumerate(names)], ignore_index=True)
    planes = planes[["plane"] + [c for c in planes.columns if c != "plane"]]
    run = dict(result.run)
    located = homs["status"] != "lost"
    run.update({
        "references": [key], "keyframe": kp.frame,
        "share_of_frames_located": {key: float(located.mean()) if len(homs) else 0.0},
        "planes": {kp.plane_names[k]: {"aois": [a.name for a, j in zip(kp.aois, kp.plane_of, strict=True)
                                                if j == k],
                                       "share_of_frames_located": result.run["share_of_frames_located"][n],
                                       "registrations": result.run["registrations"][n]}
                   for k, n in enumerate(names)},
        "registrations": {key: int(sum(result.run["registrations"].values()))},
    })
    return MappingResult(gaze, {key: per_ref}, {key: homs}, [kp.key], list(kp.aois), run,
                         result.scene_gaze, {key: planes})


def _merged_positions(result: MappingResult, kp: KeyframePlanes,
                      plane_idx: NDArray[np.intp]) -> pd.DataFrame:
    """Keyframe positions of every sample: from the plane it was mapped on, else from the
    located plane nearest to its own region there (an estimate off every plane)."""
    tables = [result.per_reference[p.name] for p in kp.planes]
    xy = np.stack([t[["x", "y"]].to_numpy(np.float64) for t in tables])  # (P, N, 2)
    dist = np.stack([_box_distance(xy[k], kp.regions[k]) for k in range(len(tables))])
    dist[~np.isfinite(xy).all(axis=2)] = np.inf
    pick = np.where(plane_idx >= 0, plane_idx, np.argmin(dist, axis=0))
    n = xy.shape[1]
    out = xy[pick, np.arange(n)]
    visible = np.isfinite(out).all(axis=1)
    return pd.DataFrame({"timestamp": tables[0]["timestamp"], "frame": tables[0]["frame"],
                         "visible": visible.astype(int), "x": out[:, 0], "y": out[:, 1]})


def _box_distance(xy: Array, region: Array) -> Array:
    lo, hi = region.min(axis=0), region.max(axis=0)
    with np.errstate(invalid="ignore"):
        d = np.maximum(np.maximum(lo - xy, xy - hi), 0.0)
    return np.hypot(d[:, 0], d[:, 1])


def _merged_homographies(result: MappingResult, kp: KeyframePlanes, plane_idx: NDArray[np.intp],
                         sample_frame: NDArray[np.int64]) -> pd.DataFrame:
    """One row per frame: the plane most of the frame's mapped samples fell on, else the
    located plane with the most inliers; ``plane`` names it (its top ROI)."""
    tables = [result.homographies[p.name] for p in kp.planes]
    frames = tables[0]["frame"].to_numpy(np.int64)
    n_planes = len(tables)
    votes = np.zeros((len(frames), n_planes))
    ok = (plane_idx >= 0) & (sample_frame >= frames[0]) & (sample_frame <= frames[-1])
    np.add.at(votes, (sample_frame[ok] - frames[0], plane_idx[ok]), 1)
    status = np.stack([t["status"].to_numpy() for t in tables])  # (P, F)
    inliers = np.stack([t["inliers"].to_numpy(np.float64) for t in tables])
    located = status != "lost"
    rank = np.where(located, inliers + 1, 0.0).T  # (F, P)
    pick = np.where(votes.max(axis=1) > 0, np.argmax(votes, axis=1), np.argmax(rank, axis=1))
    cols = np.arange(len(frames))
    out = tables[0][["frame", "timestamp"]].copy()
    out["status"] = status[pick, cols]
    out["inliers"] = inliers[pick, cols].astype(np.int64)
    hcols = [f"h{i}{j}" for i in range(3) for j in range(3)]
    hs = np.stack([t[hcols].to_numpy(np.float64) for t in tables])  # (P, F, 9)
    out[hcols] = hs[pick, cols]
    out["plane"] = np.where(located[pick, cols], np.array(kp.plane_names, dtype=object)[pick], "")
    return out
