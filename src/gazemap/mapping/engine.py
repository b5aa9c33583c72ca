"""``map_recording``: register every frame to the references and map every gaze sample.

The work is split into chunks of ``TrackerConfig.chunk_frames`` frames; each chunk
starts with a fresh search (an anchor frame), so chunks are independent units that a
cache or a cluster can hold or run on their own; here a pool of threads computes them.
Each gaze sample is mapped with the frames around its own timestamp: its undistorted
position is carried to the reference by their homographies and the results are blended
by time.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from .. import __version__
from .._imaging import in_mask, inside
from ..camera import RawLattice
from ..errors import CancelledError, ConfigError
from ..recording import LOW_CONFIDENCE, Recording, check_clock
from ..references import Reference, load_reference
from ..tracking.anchor import (
    LOST,
    REGISTERED,
    TRACKED,
    AnchorTracker,
    ChunkResult,
    PreparedReference,
    prepare_reference,
)
from ..tracking.config import TrackerConfig
from ..tracking.homography import apply
from ..video import VideoReader, bracket, nearest
from .aoi import AOI, assign, hit_table, whole_image_aoi
from .cache import ChunkCache, digest, fingerprint_file
from .clock import CLOCK_NOTE
from .occlusion import OcclusionConfig, ReferencePyramid, changing_content, firm_samples, patch_scores
from .timeline import CUBIC_REACH, located_positions

__all__ = ["MapConfig", "MappingResult", "map_recording", "register_chunks", "chunk_numbers",
           "cache_keys", "recording_digest", "reference_digest", "keyed_settings", "STATUSES"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
STATUSES = ("mapped", "off_reference", "not_visible", "occluded", "low_confidence", "outside_video")
"""A gaze sample's status: on a located reference (``mapped``); off every reference while
one is located in the frame (``off_reference``); no reference located at its time
(``not_visible``); on a located reference behind something in front (``occluded``);
below ``MapConfig.low_confidence``; outside the mapped section or video."""
TRACK_STATUS = {0: "lost", 1: "registered", 2: "tracked", 3: "corrected", 4: "repeated"}
"""Per-frame status names; 3 and 4 are the chain method's (composed through nearby frames;
the previous transform repeated)."""
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class MapConfig:
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    low_confidence: float = LOW_CONFIDENCE
    """Samples below this confidence are reported, not mapped (0..1)."""
    balance: float = 1.0
    """Undistorted pinhole view as in the thesis (R = I, balance 1, same size)."""
    keyframe_polish: bool = False
    """Keyframe mode: polish registrations and align tracked frames densely
    (``TrackerConfig.polish`` and ``snap_dense``, both set from this).  Off: against
    a keyframe (noise, compression and vignetting of the video in it) it made the calm and
    fast scenes' errors worse (median 0.047 -> 0.059 and 0.063 -> 0.078 %, p95 0.125 ->
    0.245 % on the calm one), the crowd and walk better (walk median 0.096 -> 0.075 %)."""
    cubic_reach: float = CUBIC_REACH
    """Where the cubic through the reference's corners in four frames does not outline a
    view (their corners straddle a frame's horizon, or the cubic's outline is not convex),
    a gaze sample is placed on the cubic through its positions in the four frames only
    where all four put it within this many times the reference's size of the reference;
    elsewhere on the straight line between its two frames (see ``_near``) (reference sizes)."""
    occlusion_check: str = "auto"
    """``auto``: a sample whose surroundings in the frame do not match the reference is
    reported occluded; ``off``: never (a reference showing changing content, a screen).
    Applied as the outputs are assembled, so it is not part of the cache key."""
    changing_share: float = 0.5
    """An AOI is suggested to show changing content where at least this share of its
    occluded samples came while its reference was registered firmly, at least as many
    inliers as its median located frame; a person in front takes points from view (share)."""
    changing_occluded: float = 0.25
    """... and at least this share of its samples (and 10) were called occluded (share)."""
    workers: int = 0
    """Threads that compute chunks at once; 0: one per CPU core, at most 4 (count).  The
    results do not depend on it (nor on the cache key): each chunk is computed alike."""
    keyframe_margin: float = 0.04
    """Keyframe mode: each ROI's plane also takes this share of the ROI's size on every
    side, for the ROI's own border (the edge of a picture against its frame) (share).
    Wider margins take in the frame and the wall, alike around every picture of a
    gallery: at 0.1 one picture's plane was registered onto another (precision 0.95
    instead of 1.0 on the fast scenes); 0 located 1-3 % fewer samples on one of them."""

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ConfigError(f"workers must be 0 (one per core) or more, got {self.workers}")
        if self.occlusion_check not in ("auto", "off"):
            raise ConfigError(f"occlusion_check must be auto or off, not {self.occlusion_check!r}")
        if self.cubic_reach < 0:
            raise ConfigError(f"cubic_reach must be 0 or more, got {self.cubic_reach}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class MappingResult:
    """The content of a mapping output folder, as DataFrames."""

    gaze: pd.DataFrame
    per_reference: dict[str, pd.DataFrame]
    homographies: dict[str, pd.DataFrame]
    references: list[Reference]
    aois: list[AOI]
    run: dict[str, Any]
    scene_gaze: pd.DataFrame | None = None
    """The input gaze in raw scene pixels: timestamp, x, y, confidence (one row per sample)."""
    planes: dict[str, pd.DataFrame] = field(default_factory=dict)
    """Keyframe mode: per reference, the homographies of each of its planes (the table of
    ``homographies`` with a first column ``plane``, one row per plane and frame)."""
    aoi_hits: pd.DataFrame | None = None
    """Every AOI's hits (:func:`~gazemap.mapping.aoi.hit_table`), as read from an output
    folder; None: computed from ``gaze`` and ``aois`` where asked for (:meth:`hits`)."""

    def hits(self) -> pd.DataFrame:
        """Every AOI's hits: one row per mapped sample and AOI it lies in."""
        return self.aoi_hits if self.aoi_hits is not None else hit_table(self.aois, self.gaze)


# ---------------------------------------------------------------------------- main entry
def map_recording(
    recording: Recording,
    references: Sequence[Reference | str | Path],
    aois: list[AOI] | None = None,
    *,
    config: MapConfig = MapConfig(),
    frames: tuple[int, int] | None = None,
    cache_dir: Path | None = None,
    progress: Progress | None = None,
    cancel: Callable[[], bool] | None = None,
) -> MappingResult:
    """Map every gaze sample of ``recording`` onto ``references`` (loaded references, or
    paths of reference images) and their AOIs.

    ``frames`` = (first, stop) restricts the job to a section (stop exclusive); samples
    outside it get status ``outside_video``.  ``cancel`` is polled once per frame; when
    it returns True a :class:`~gazemap.errors.CancelledError` is raised.
    """
    if not references:
        raise ConfigError("at least one reference is needed")
    check_clock(recording)
    loaded = [r if isinstance(r, Reference) else load_reference(r) for r in references]
    names = [r.name for r in loaded]
    if len(set(names)) != len(names):
        raise ConfigError(f"reference names must differ: {', '.join(names)}")
    aois = list(aois) if aois else [whole_image_aoi(r.name, *r.size) for r in loaded]
    f0, f1 = frames if frames is not None else (0, recording.frame_count)
    if not 0 <= f0 < f1 <= recording.frame_count:
        raise ConfigError(f"section {f0}..{f1 - 1} is outside the video (0..{recording.frame_count - 1})")
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    p = recording.camera.undistorted_camera_matrix(config.balance)
    prepared = [prepare_reference(r, config.tracker) for r in loaded]
    timings["reference_features_s"] = time.perf_counter() - t_start
    t = time.perf_counter()
    job = _Job(recording, prepared, p, config, cache_dir, progress, cancel)
    hs, status, inliers, occl, cached = job.run(f0, f1)
    stage = time.perf_counter() - t
    share = min(1.0, job.decode_s / job.busy_s) if job.busy_s > 0 else 0.0
    timings["decode_s"] = stage * share  # the stage's wall time, split as the threads spent it
    timings["registration_s"] = stage - timings["decode_s"]
    t = time.perf_counter()
    result = _assemble(recording, loaded, aois, config, (f0, f1), job.gaze_und, hs, status,
                       inliers, occl)
    timings["mapping_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    n_frames = f1 - f0
    result.run.update({
        "gazemap_version": __version__, "opencv_version": cv2.__version__, "method": "anchor",
        "frames": [f0, f1 - 1], "frames_processed": n_frames, "chunks_from_cache": cached[0],
        "reference_chunks_from_cache": cached[1], "workers": job.workers,
        "frames_per_second": n_frames / max(timings["total_s"], 1e-9), "timings": timings,
        "config": config.to_dict(), "references": names,
        "undistorted_camera_matrix": p.tolist(),
    })
    finish(result, recording)
    return result


def cache_keys(rec: Recording, references: Sequence[Reference], config: MapConfig) -> dict[str, str]:
    """The cache key of each reference's registrations in ``rec``: one cache entry per
    reference and chunk.  A reference's results do not depend on the other references
    (nor on its name), so adding one, or another ROI's plane, leaves the others' entries
    valid; they do depend on the gaze (the search looks around it, the occlusion checks
    read it) and on every setting but those in ``_NOT_KEYED``."""
    common = digest("anchor-v19", recording_digest(rec), keyed_settings(config))
    return {r.name: digest(common, reference_digest(r)) for r in references}


def recording_digest(rec: Recording) -> str:
    """A digest of what registration reads of a recording: the video's content, the
    frame and gaze times, the gaze and the camera."""
    g = rec.gaze
    return digest(fingerprint_file(rec.video_path), rec.frame_times, g.timestamps, g.xy,
                  g.confidence, rec.camera.to_dict())


def reference_digest(ref: Reference) -> str:
    """A digest of a reference's image and mask (not its name)."""
    return digest(ref.image, ref.mask)


def keyed_settings(config: MapConfig) -> dict[str, Any]:
    """The settings the per-frame registrations depend on."""
    return {k: v for k, v in config.to_dict().items() if k not in _NOT_KEYED}


def chunk_numbers(frame_count: int, config: MapConfig, frames: tuple[int, int] | None = None) -> range:
    """The numbers of the work chunks that frames ``frames`` (first, stop) lie in."""
    f0, f1 = frames if frames is not None else (0, frame_count)
    size = config.tracker.chunk_frames
    return range(f0 // size, (f1 - 1) // size + 1)


def register_chunks(recording: Recording, references: Sequence[Reference | str | Path],
                    chunks: Sequence[int], *, config: MapConfig = MapConfig(), cache_dir: Path,
                    progress: Progress | None = None,
                    cancel: Callable[[], bool] | None = None) -> int:
    """Register the frames of the work chunks ``chunks`` (:func:`chunk_numbers`) to
    ``references`` and keep the results in the cache at ``cache_dir``, where they are not
    there already; :func:`map_recording` with the same cache and settings then reads them
    instead of computing them.  Each chunk starts with a fresh search, so chunks can be
    computed apart (on a cluster) and give what one job would.  Returns the number of
    chunk-reference pairs computed."""
    check_clock(recording)
    loaded = [r if isinstance(r, Reference) else load_reference(r) for r in references]
    prepared = [prepare_reference(r, config.tracker) for r in loaded]
    p = recording.camera.undistorted_camera_matrix(config.balance)
    job = _Job(recording, prepared, p, config, Path(cache_dir), progress, cancel)
    return job.precompute(chunks)


def finish(result: MappingResult, rec: Recording) -> None:
    """Add what analyses and videos need later: the recording, its camera and clock, and
    the input gaze in raw scene pixels."""
    result.run.update({
        "camera": rec.camera.to_dict(), "first_frame_time": float(rec.frame_times[0]),
        "frame_rate": rec.frame_rate,
        "recording": str(Path(rec.metadata.get("root", rec.video_path.parent)).resolve()),
        "recording_format": rec.metadata.get("format", "unknown"),
        "generic": rec.metadata.get("generic"),  # the gaze table route's options, to read it again
        "time": {"convention": CLOCK_NOTE, "clock": rec.metadata.get("clock", "one clock for gaze and video"),
                 "first_frame_timestamp": float(rec.frame_times[0])},
    })
    g = rec.gaze
    result.scene_gaze = pd.DataFrame({"timestamp": g.timestamps, "x": g.xy[:, 0], "y": g.xy[:, 1],
                                      "confidence": g.confidence})


# ---------------------------------------------------------------------------- registration
class _Job:
    def __init__(self, rec: Recording, prepared: list, p: Array, config: MapConfig,
                 cache_dir: Path | None, progress: Progress | None,
                 cancel: Callable[[], bool] | None):
        self.rec, self.prepared, self.p, self.cfg = rec, prepared, p, config
        self.progress, self.cancel = progress, cancel
        self.decode_s = 0.0  # time spent waiting for decoded frames, summed over threads
        self.busy_s = 0.0  # time spent computing chunks, summed over threads
        self.workers = config.workers or min(4, os.cpu_count() or 1)
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._done = self._total = 0  # frames done and to do (progress)
        self.pyramids = {r.reference.name: ReferencePyramid(r.reference.gray) for r in prepared}
        self.lattice = RawLattice(rec.camera, p)  # shared by the job's trackers
        g = rec.gaze
        self.gaze_und = rec.camera.undistorted_from_raw(g.xy, p)
        self.near = nearest(rec.frame_times, g.timestamps, tolerance=rec.frame_interval)
        order = np.where(self.near < 0, np.iinfo(np.int64).max, self.near)
        self.lo = np.searchsorted(order, np.arange(rec.frame_count), side="left")
        self.hi = np.searchsorted(order, np.arange(rec.frame_count), side="right")
        keys = cache_keys(rec, [r.reference for r in prepared], config)
        self.caches = {n: ChunkCache(cache_dir, key) for n, key in keys.items()}

    def run(self, f0: int, f1: int) -> tuple[dict[str, Array], dict[str, NDArray[np.int8]],
                                             dict[str, NDArray[np.int32]], dict[str, Array],
                                             tuple[int, int]]:
        """Per-frame results of frames ``f0..f1-1``, and how many chunks (every reference)
        and chunk-reference pairs came from the cache.  Chunks not in the cache are
        computed by ``workers`` threads, each decoding its own runs of consecutive chunks."""
        size = self.cfg.tracker.chunk_frames
        names = [r.reference.name for r in self.prepared]
        first, last = f0 // size, (f1 - 1) // size
        c_start, c_stop = self._span(first)[0], self._span(last)[1]
        chunks = {c: {n: self.caches[n].load(c) for n in names} for c in range(first, last + 1)}
        todo = [c for c, data in chunks.items() if any(d is None for d in data.values())]
        cached = len(chunks) - len(todo)
        from_cache = sum(d is not None for data in chunks.values() for d in data.values())
        self._done, self._total = 0, c_stop - c_start
        if cached:
            self._report(sum(stop - a for a, stop in (self._span(c) for c in chunks if c not in todo)))
        threaded = self.workers > 1
        runs = _runs(todo, 2 * self.workers if threaded else 1)
        if threaded and len(runs) > 1:
            self._in_threads(runs, chunks)
        else:
            for run in runs:
                self._compute_run(run, chunks)
        hs = {n: np.full((c_stop - c_start, 3, 3), np.nan) for n in names}
        st = {n: np.zeros(c_stop - c_start, np.int8) for n in names}
        inl = {n: np.zeros(c_stop - c_start, np.int32) for n in names}
        occl = {n: np.full(len(self.rec.gaze), np.nan) for n in names}
        for c, data in chunks.items():
            a, b = (i - c_start for i in self._span(c))
            for n, d in data.items():
                assert d is not None
                hs[n][a:b], st[n][a:b], inl[n][a:b] = d["h"], d["s"], d["i"]
                occl[n][d["oi"]] = d["ov"]
        t = time.perf_counter()
        with VideoReader(self.rec.video_path) as reader:
            for b in range((first + 1) * size, c_stop, size):
                self._hand_over(reader, b, c_start, min(b + size, c_stop), hs, st, inl, occl)
        self.busy_s += time.perf_counter() - t
        sl = slice(f0 - c_start, f1 - c_start)
        return ({n: hs[n][sl] for n in names}, {n: st[n][sl] for n in names},
                {n: inl[n][sl] for n in names}, occl, (cached, from_cache))

    def precompute(self, numbers: Sequence[int]) -> int:
        """Compute the chunks ``numbers`` not in the cache yet and cache them; the number
        of chunk-reference pairs computed."""
        names = [r.reference.name for r in self.prepared]
        chunks = {c: {n: self.caches[n].load(c) for n in names} for c in sorted(set(numbers))}
        todo = [c for c, data in chunks.items() if any(d is None for d in data.values())]
        missing = sum(d is None for data in chunks.values() for d in data.values())
        self._done, self._total = 0, sum(b - a for a, b in map(self._span, todo))
        for run in _runs(todo, 1):
            self._compute_run(run, chunks, 1 if self.workers == 1 else 0)
        return missing

    def _in_threads(self, runs: list[list[int]], chunks: dict[int, dict[str, Any]]) -> None:
        """Compute ``runs`` in a pool of threads (OpenCV and the decoder release Python's
        lock); the first error stops the others at their next frame and is raised.  BLAS,
        OpenCV and each thread's decoder run one thread meanwhile: the threads are the
        parallelism, and the libraries' own threads waiting for work took the cores from
        them (BLAS: the whole-frame ORB match is a matrix product,
        :func:`~gazemap.tracking.features.two_nearest`; holding OpenCV and the decoders
        saved 1-7 % of the one-reference job's CPU time)."""
        with threadpool_limits(1, user_api="blas"), _opencv_threads(1), \
                ThreadPoolExecutor(min(self.workers, len(runs)), thread_name_prefix="gazemap") as pool:
            futures = [pool.submit(self._compute_run, run, chunks, 1) for run in runs]
            try:
                for future in as_completed(futures):
                    future.result()
            except BaseException:
                self._stop.set()
                pool.shutdown(wait=True, cancel_futures=True)
                raise

    def _compute_run(self, run: list[int], chunks: dict[int, dict[str, Any]],
                     decoder_threads: int = 0) -> None:
        """Compute the chunks of ``run`` (consecutive numbers) and cache them, decoding the
        video once straight through (``decoder_threads``: 0 lets FFmpeg choose): the
        frames a chunk looked ahead at start the next."""
        ahead, n_frames = self.cfg.tracker.chunk_lookahead, self.rec.frame_count
        t = time.perf_counter()
        with VideoReader(self.rec.video_path, threads=decoder_threads) as reader:
            gen = self._timed(reader.frames(self._span(run[0])[0], n_frames))
            kept: list[tuple[int, NDArray[np.uint8]]] = []
            for c in run:
                a, b = self._span(c)
                missing = [r for r in self.prepared if chunks[c][r.reference.name] is None]
                extra = min(ahead, n_frames - b)
                tail: list[tuple[int, NDArray[np.uint8]]] = []
                frames = _with_tail(kept, itertools.islice(gen, b - a + extra - len(kept)), b, tail)
                computed = self._compute(missing, frames, a, b - a, extra)
                kept = tail
                for n, arrays in computed.items():
                    self.caches[n].save(c, arrays)
                    chunks[c][n] = arrays
        with self._lock:
            self.busy_s += time.perf_counter() - t

    def _span(self, c: int) -> tuple[int, int]:
        """First and stop frame of chunk ``c``."""
        size = self.cfg.tracker.chunk_frames
        return c * size, min((c + 1) * size, self.rec.frame_count)

    def _report(self, frames: int) -> None:
        """Count ``frames`` more as done and tell the progress callback (from any thread;
        once per frame computed)."""
        with self._lock:
            self._done += frames
            if self.progress is not None:
                self.progress(self._done, self._total)

    def _hand_over(self, reader: VideoReader, b: int, c_start: int, stop: int,
                   hs: dict[str, Array], st: dict[str, NDArray[np.int8]],
                   inl: dict[str, NDArray[np.int32]], occl: dict[str, Array]) -> None:
        """Follow each reference located in the last frame before the chunk boundary ``b``
        into the frames of the chunk where its fresh search missed it (before ``stop``).
        Chunks stay independent (and cached) as they are; this joins them after."""
        k = b - c_start
        for ref in self.prepared:
            n = ref.reference.name
            if st[n][k - 1] == LOST or st[n][k] != LOST:
                continue
            located = np.nonzero(st[n][k:stop - c_start])[0]
            end = b + (int(located[0]) if located.size else stop - b)
            tracker = AnchorTracker(self.rec.camera, self.p, [ref], self.cfg.tracker, self.lattice)
            scores: dict[str, list[tuple[NDArray[np.intp], Array]]] = {n: []}
            frames = self._timed(reader.frames(b - 1, end))
            for index, gray, h, count, motion in tracker.follow_on(ref, hs[n][k - 1], frames):
                j = index - c_start
                hs[n][j], st[n][j], inl[n][j] = h, TRACKED, count
                self._occlusion([ref], index, gray, {n: h}, scores, motion)
            for idx, val in scores[n]:
                occl[n][idx] = val

    def _timed(self, frames: Frames) -> Frames:
        """``frames``, adding the time spent decoding them to ``decode_s``."""
        while True:
            t = time.perf_counter()
            item = next(frames, None)
            with self._lock:
                self.decode_s += time.perf_counter() - t
            if item is None:
                return
            yield item

    def _compute(self, refs: list[PreparedReference], frames: Iterator[tuple[int, NDArray[np.uint8]]],
                 start: int, count: int, ahead: int = 0) -> dict[str, dict[str, np.ndarray]]:
        """Register ``count`` frames from ``start`` to ``refs``; ``ahead`` more frames are
        processed (and discarded) so that a reference found just after the chunk is
        followed back into its last frames, as it would be inside a chunk."""
        names = [r.reference.name for r in refs]
        scores: dict[str, list[tuple[NDArray[np.intp], Array]]] = {n: [] for n in names}
        newest = start - 1

        def on_frame(index: int, gray: NDArray[np.uint8], hs: dict[str, Array | None], motion: Array) -> None:
            nonlocal newest
            if self._stop.is_set() or (self.cancel is not None and self.cancel()):
                raise CancelledError("cancelled by the user")
            if index < start + count:
                self._occlusion(refs, index, gray, hs, scores, motion)
                if index > newest:  # not a frame filled in backwards, counted before
                    newest = index
                    self._report(1)

        tracker = AnchorTracker(self.rec.camera, self.p, refs, self.cfg.tracker, self.lattice)
        res: ChunkResult = tracker.run_chunk(frames, start, count + ahead, on_frame, self._gaze_at,
                                             core=count)
        out: dict[str, dict[str, np.ndarray]] = {}
        for n in names:
            idx, val = _latest(scores[n])
            out[n] = {"h": res.homographies[n][:count], "s": res.status[n][:count],
                      "i": res.inliers[n][:count], "oi": idx, "ov": val}
        return out

    def _confident_samples(self, index: int) -> NDArray[np.intp]:
        """Confident gaze samples whose nearest frame is ``index``."""
        idx = np.arange(self.lo[index], self.hi[index])
        return idx[self.rec.gaze.confidence[idx] >= self.cfg.low_confidence]

    def _gaze_at(self, index: int) -> Array | None:
        """Mean raw gaze of the confident samples nearest to frame ``index``."""
        idx = self._confident_samples(index)
        if idx.size == 0:
            return None
        xy = self.rec.gaze.xy[idx]
        return xy.mean(axis=0) if np.isfinite(xy).all() else None

    def _occlusion(self, refs: list[PreparedReference], index: int, gray: NDArray[np.uint8],
                   hs: dict[str, Array | None], scores: dict[str, list[tuple[NDArray[np.intp], Array]]],
                   motion: Array) -> None:
        """Occlusion scores of the confident samples nearest to frame ``index`` on each
        located reference; ``motion``: the view's motion into the frame (raw px, a vector),
        for the look through motion blur."""
        idx = self._confident_samples(index)
        if idx.size == 0:
            return
        g = self.rec.gaze
        for ref in refs:
            name = ref.reference.name
            h = hs.get(name)
            if h is None:
                continue
            on = inside(apply(h, self.gaze_und[idx]), ref.reference.size)
            if on.any():
                s = patch_scores(gray, self.pyramids[name], h, self.rec.camera, self.p,
                                 g.xy[idx[on]], self.cfg.occlusion, motion)
                scores[name].append((idx[on], s))


Frames = Iterator[tuple[int, NDArray[np.uint8]]]
_NOT_KEYED = ("workers", "occlusion_check", "changing_share", "changing_occluded")
"""MapConfig fields the per-frame results do not depend on (not in the cache key)."""


def _latest(scores: list[tuple[NDArray[np.intp], Array]]) -> tuple[NDArray[np.intp], Array]:
    """The occlusion scores of each sample, the latest where a frame was scored again
    (its homography moved by the tracker afterwards)."""
    if not scores:
        return np.zeros(0, np.intp), np.zeros(0)
    idx = np.concatenate([s[0] for s in scores])
    val = np.concatenate([s[1] for s in scores])
    last = len(idx) - 1 - np.unique(idx[::-1], return_index=True)[1]
    return idx[last], val[last]


_OPENCV_LOCK = threading.Lock()
# while jobs hold OpenCV's threads: the count from before the first, then one entry a hold
_OPENCV_HOLDS: list[int] = []


@contextmanager
def _opencv_threads(n: int) -> Iterator[None]:
    """OpenCV's own threads held to ``n`` meanwhile.  The setting is the process's: jobs
    that overlap (the web app's) hold it together, and the last one out puts back what
    was there before the first."""
    with _OPENCV_LOCK:
        if not _OPENCV_HOLDS:
            _OPENCV_HOLDS.append(cv2.getNumThreads())
        _OPENCV_HOLDS.append(n)
        cv2.setNumThreads(n)
    try:
        yield
    finally:
        with _OPENCV_LOCK:
            _OPENCV_HOLDS.pop()
            if len(_OPENCV_HOLDS) == 1:
                cv2.setNumThreads(_OPENCV_HOLDS.pop())


def _runs(chunks: list[int], pieces: int) -> list[list[int]]:
    """``chunks`` (ascending) as runs of consecutive numbers, cut so that there are at
    least ``pieces`` runs where there are enough chunks, of nearly equal length."""
    longest = max(1, -(-len(chunks) // max(1, pieces)))
    runs: list[list[int]] = []
    for c in chunks:
        if runs and c == runs[-1][-1] + 1 and len(runs[-1]) < longest:
            runs[-1].append(c)
        else:
            runs.append([c])
    return runs


def _with_tail(kept: list[tuple[int, NDArray[np.uint8]]], frames: Frames, stop: int,
               tail: list[tuple[int, NDArray[np.uint8]]]) -> Frames:
    """``kept`` then ``frames``, decoded as they are asked for; frames from ``stop`` on are
    also collected in ``tail`` (the next chunk starts with them).  Luma views hold their
    decoder buffer, so they stay valid."""
    for item in itertools.chain(kept, frames):
        if item[0] >= stop:
            tail.append(item)
        yield item


def _assemble(rec: Recording, references: list[Reference], aois: list[AOI], config: MapConfig,
              section: tuple[int, int], und: Array, hs: dict[str, Array],
              status: dict[str, NDArray[np.int8]], inliers: dict[str, NDArray[np.int32]],
              occl: dict[str, Array]) -> MappingResult:
    f0, f1 = section
    g = rec.gaze
    n = len(g)
    t = g.timestamps
    half = rec.frame_interval / 2
    in_section = (t >= rec.frame_times[f0] - half) & (t <= rec.frame_times[f1 - 1] + half)
    i0, i1, w = bracket(rec.frame_times, t)
    near = np.where(w > 0.5, i1, i0)
    per_ref, pos, on = {}, {}, {}
    for r in references:
        xy = located_positions(hs[r.name], f0, i0, i1, w, und, in_section, rec.frame_times, r.size,
                                config.cubic_reach, r.region)
        pos[r.name] = xy
        on[r.name] = inside(xy, r.size) & in_mask(r.mask, xy)
        per_ref[r.name] = pd.DataFrame({"timestamp": t, "frame": near,
                                        "visible": np.isfinite(xy).all(axis=1).astype(int),
                                        "x": xy[:, 0], "y": xy[:, 1]})
    chosen = np.full(n, -1)
    best = np.full(n, -1.0)
    k_near = np.clip(near - f0, 0, f1 - f0 - 1)
    for j, r in enumerate(references):
        score = np.where(on[r.name], inliers[r.name][k_near].astype(float), -1.0)
        better = on[r.name] & (score > best)
        chosen[better], best[better] = j, score[better]
    ref_name = np.array([r.name for r in references] + [""], dtype=object)[chosen]
    ref_xy = np.full((n, 2), np.nan)
    occluded = np.zeros(n, bool)
    for j, r in enumerate(references):
        m = chosen == j
        ref_xy[m] = pos[r.name][m]
        s = occl[r.name][m]
        occluded[m] = np.isfinite(s) & (s < config.occlusion.threshold)
    firm = firm_samples([r.name for r in references], chosen, inliers, status, k_near, LOST)
    hints = changing_content(aois, ref_name, ref_xy, occluded & (chosen >= 0), firm,
                             config.changing_share, config.changing_occluded) \
        if config.occlusion_check == "auto" else []
    occluded &= config.occlusion_check == "auto"
    for a in (a for a in aois if a.dynamic):
        occluded &= ~((ref_name == a.reference) & AOI.inside(a.coords(ref_xy)))
    low = g.confidence < config.low_confidence
    st = np.full(n, "not_visible", dtype=object)
    st[np.any([status[r.name][k_near] != LOST for r in references], axis=0)] = "off_reference"
    st[chosen >= 0] = "mapped"
    st[(chosen >= 0) & occluded] = "occluded"
    st[low] = "low_confidence"
    st[~in_section] = "outside_video"
    aoi_name, aoi_uv = assign(aois, ref_name, ref_xy, st == "mapped")
    gaze = pd.DataFrame({
        "timestamp": t, "frame": np.where(in_section, near, -1), "status": st,
        "aoi": aoi_name, "aoi_x": aoi_uv[:, 0], "aoi_y": aoi_uv[:, 1],
        "reference": np.where(st == "outside_video", "", ref_name),
        "ref_x": np.where(st == "outside_video", np.nan, ref_xy[:, 0]),
        "ref_y": np.where(st == "outside_video", np.nan, ref_xy[:, 1]),
        "confidence": g.confidence,
    })
    homs = {r.name: _homography_table(rec, f0, hs[r.name], status[r.name], inliers[r.name])
            for r in references}
    counts = {s: int((st == s).sum()) for s in STATUSES}
    located = {r.name: float(np.mean(status[r.name] != LOST)) for r in references}
    run = {"status_counts": counts, "share_of_frames_located": located,
           "registrations": {r.name: int((status[r.name] == REGISTERED).sum()) for r in references},
           "hints": hints}
    return MappingResult(gaze, per_ref, homs, references, aois, run)


def _homography_table(rec: Recording, f0: int, hs: Array, status: NDArray[np.int8],
                      inliers: NDArray[np.int32]) -> pd.DataFrame:
    frames = np.arange(f0, f0 + len(hs))
    df = pd.DataFrame({"frame": frames, "timestamp": rec.frame_times[frames],
                       "status": [TRACK_STATUS[int(s)] for s in status], "inliers": inliers})
    flat = hs.reshape(-1, 9)
    for k in range(9):
        df[f"h{k // 3}{k % 3}"] = flat[:, k]
    return df
