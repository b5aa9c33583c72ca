"""``gazemap map --method chain``: the thesis's pipeline (see :mod:`gazemap.tracking.chain`)
with the common outputs, and ``gazemap precompute`` to fill its matrix cache."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..recording import Recording, check_clock
from ..tracking.chain import ChainConfig, ChainTracker, PairCache, cache_path, feature_name
from ..video import VideoReader
from .assemble import assemble, complete
from .cache import digest, fingerprint_file
from .config import MapConfig
from .keyframe import keyframe_aois
from .result import MappingResult

__all__ = ["map_chain", "precompute", "chain_key"]

Progress = Callable[[int, int], None]


def chain_key(rec: Recording, p: np.ndarray, cfg: ChainConfig) -> str:
    """Cache key of pair matrices: the video, the camera and the settings pairs depend on."""
    pair_settings = {k: v for k, v in cfg.to_dict().items()
                     if k in ("unsharp_sigma", "unsharp_amount", "clahe_clip", "clahe_tile", "features",
                              "surf_hessian", "ratio", "ransac_px", "min_matches", "central_rect")}
    return digest("chain-v2", fingerprint_file(rec.video_path), rec.camera.to_dict(), p, pair_settings,
                  feature_name(cfg))


def _tracker(rec: Recording, config: MapConfig, cfg: ChainConfig, cache_dir: Path | None
             ) -> tuple[ChainTracker, PairCache, np.ndarray]:
    p = rec.camera.undistorted_camera_matrix(config.balance)
    cache = PairCache(cache_path(cache_dir, chain_key(rec, p, cfg)))
    return ChainTracker(rec.camera, p, cfg, cache), cache, p


def _run(tracker: ChainTracker, cache: PairCache, rec: Recording, f0: int, f1: int,
         progress: Progress | None, cancel: Callable[[], bool] | None):
    try:
        with VideoReader(rec.video_path) as reader:
            return tracker.run(reader.frames(f0, f1), f0, f1, progress, cancel)
    finally:
        cache.save()  # what was computed is kept, also when cancelled


def key_from_frames(prev_from_cur: np.ndarray, key: int) -> np.ndarray:
    """Accumulate consecutive transforms and carry every frame to frame ``key`` (an index
    into the section): frames after it forwards, frames before it by backtracking."""
    start_from = np.empty_like(prev_from_cur)
    start_from[0] = np.eye(3)
    for k in range(1, len(prev_from_cur)):
        start_from[k] = start_from[k - 1] @ prev_from_cur[k]
    out = np.linalg.inv(start_from[key]) @ start_from
    return out / out[:, 2:3, 2:3]


def map_chain(recording: Recording, keyframe: int, raw_aois: list[dict[str, Any]] | None = None, *,
              config: MapConfig = MapConfig(), chain: ChainConfig = ChainConfig(),
              frames: tuple[int, int] | None = None, cache_dir: Path | None = None,
              progress: Progress | None = None, cancel: Callable[[], bool] | None = None) -> MappingResult:
    """Map gaze onto the undistorted keyframe by chaining inter-frame homographies.

    ``raw_aois`` are ROIs with corners in raw pixels of the keyframe (as clicked on the
    video); ``frames`` = (first, stop) is the section, which must hold the keyframe.
    """
    check_clock(recording)
    f0, f1 = frames if frames is not None else (0, recording.frame_count)
    if not 0 <= f0 < f1 <= recording.frame_count:
        raise ConfigError(f"section {f0}..{f1 - 1} is outside the video (0..{recording.frame_count - 1})")
    if not f0 <= keyframe < f1:
        raise ConfigError(f"keyframe {keyframe} is outside the section {f0}..{f1 - 1}")
    t_start = time.perf_counter()
    ref, aois = keyframe_aois(recording, keyframe, raw_aois, config)
    tracker, cache, p = _tracker(recording, config, chain, cache_dir)
    cached_before = len(cache.pairs)
    t = time.perf_counter()
    res = _run(tracker, cache, recording, f0, f1, progress, cancel)
    timings = {"registration_s": time.perf_counter() - t}
    hs = key_from_frames(res.prev_from_cur, keyframe - f0)
    und = recording.camera.undistorted_from_raw(recording.gaze.xy, p)
    t = time.perf_counter()
    occl = np.full(len(recording.gaze), np.nan)
    result = assemble(recording, [ref], aois, config, (f0, f1), und, {ref.name: hs},
                       {ref.name: res.status}, {ref.name: res.inliers}, {ref.name: occl})
    timings["mapping_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    counts = {name: int((res.status == code).sum()) for code, name in
              ((2, "tracked"), (3, "corrected"), (4, "repeated"))}
    complete(result, recording, method="chain", section=(f0, f1), timings=timings, config=config, p=p,
             features=tracker.detector.name, keyframe=keyframe, pairs_from_cache=cached_before,
             chain_config=chain.to_dict(), central_rectangle=list(tracker.rect), transform_counts=counts)
    return result


def precompute(recording: Recording, cache_dir: Path, config: MapConfig = MapConfig(),
               chain: ChainConfig = ChainConfig(), progress: Progress | None = None,
               cancel: Callable[[], bool] | None = None) -> int:
    """Fill the chain method's matrix cache for the whole video; returns the pairs held."""
    tracker, cache, _ = _tracker(recording, config, chain, cache_dir)
    _run(tracker, cache, recording, 0, recording.frame_count, progress, cancel)
    return len(cache.pairs)
