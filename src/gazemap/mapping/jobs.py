"""Registration of a recording's work chunks: threads that each decode their own runs of
chunks, the cache the chunks are kept in, and OpenCV's threads held meanwhile.

The work is split into chunks of ``TrackerConfig.chunk_size`` frames; each chunk
starts with a fresh search (an anchor frame), so chunks are independent units that a
cache or a cluster can hold or run on their own; a :class:`Job` computes those missing
from the cache in a pool of threads and joins the chunks afterwards.
"""

from __future__ import annotations

import functools
import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray
from threadpoolctl import ThreadpoolController

from .._imaging import inside
from ..errors import CancelledError
from ..geometry import apply
from ..lattice import RawLattice
from ..recording import Recording
from ..references import Reference
from ..tracking.anchor import LOST, TRACKED, AnchorTracker, ChunkResult, PreparedReference, prepare_reference
from ..tracking.state import FrameGaze
from ..video import VideoReader, nearest
from .cache import ChunkCache, digest, fingerprint_file
from .config import MapConfig, keyed_settings
from .occlusion import ReferencePyramid, patch_scores

__all__ = ["Job", "cache_keys", "recording_digest", "reference_digest", "opencv_threads", "Progress"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
Progress = Callable[[int, int], None]


def cache_keys(rec: Recording, references: Sequence[Reference], config: MapConfig) -> dict[str, str]:
    """The cache key of each reference's registrations in ``rec``: one cache entry per
    reference and chunk.  A reference's results do not depend on the other references
    (nor on its name), so adding one, or another ROI's plane, leaves the others' entries
    valid; they do depend on the gaze (the search looks around it, the occlusion checks
    read it) and on every setting but those in ``NOT_KEYED``, as they take effect
    (settings left to the mode settled as against reference images, unless settled before)."""
    settled = replace(config, tracker=config.tracker.settled(keyframe=False))
    common = digest("anchor-v20", recording_digest(rec), keyed_settings(settled))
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


class Section(NamedTuple):
    """A section's per-frame results, per reference: ``ref_from_undistorted`` (F, 3, 3;
    NaN where not located), status and inliers per frame, and each gaze sample's
    occlusion score (NaN where none); and how many chunks (every reference) and
    chunk-reference pairs came from the cache."""

    homographies: dict[str, Array]
    status: dict[str, NDArray[np.int8]]
    inliers: dict[str, NDArray[np.int32]]
    occlusion: dict[str, Array]
    chunks_from_cache: int
    pairs_from_cache: int


class Job:
    """One mapping's registration of a section: its chunks read from the cache or computed by
    worker threads, each decoding its own runs of consecutive chunks, with progress,
    cancelling, and the occlusion scores of the gaze on each frame.  A reference's features
    (:func:`~gazemap.tracking.prepared.prepare_reference`) are computed only where it is
    registered or followed on, not where the cache holds all its chunks."""
    def __init__(self, rec: Recording, references: Sequence[Reference], p: Array, config: MapConfig,
                 cache_dir: Path | None, progress: Progress | None,
                 cancel: Callable[[], bool] | None):
        self.rec, self.refs, self.p, self.cfg = rec, list(references), p, config
        self.prepare_s = 0.0  # time spent computing the references' features
        self._prepared: dict[str, PreparedReference] = {}
        self.progress, self.cancel = progress, cancel
        self.decode_s = 0.0  # time spent waiting for decoded frames, summed over threads
        self.busy_s = 0.0  # time spent computing chunks, summed over threads
        self.workers = config.workers or min(4, os.cpu_count() or 1)
        self.chunk = config.tracker.chunk_size(rec.frame_count)  # frames a chunk
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._done = self._total = 0  # frames done and to do (progress)
        self.pyramids = {r.name: ReferencePyramid(r.gray) for r in self.refs}
        self.lattice = RawLattice(rec.camera, p)  # shared by the job's trackers
        g = rec.gaze
        self.gaze_und = rec.camera.undistorted_from_raw(g.xy, p)
        self.near = nearest(rec.frame_times, g.timestamps, tolerance=rec.frame_interval)
        order = np.where(self.near < 0, np.iinfo(np.int64).max, self.near)
        self.lo = np.searchsorted(order, np.arange(rec.frame_count), side="left")
        self.hi = np.searchsorted(order, np.arange(rec.frame_count), side="right")
        keys = cache_keys(rec, self.refs, config)
        self.caches = {n: ChunkCache(cache_dir, key) for n, key in keys.items()}

    def run(self, f0: int, f1: int) -> Section:
        """Per-frame results of frames ``f0..f1-1``, and how many chunks (every reference)
        and chunk-reference pairs came from the cache.  Chunks not in the cache are
        computed by ``workers`` threads, each decoding its own runs of consecutive chunks.
        BLAS runs one thread throughout: its idle threads wait for work spinning, and
        took a core from the registration and the decoder (the whole-frame ORB match is a
        matrix product, :func:`~gazemap.tracking.features.two_nearest`; docs/decisions.md)."""
        with _blas().limit(limits=1, user_api="blas"):
            return self._run(f0, f1)

    def _run(self, f0: int, f1: int) -> Section:
        """:meth:`run` within the limits it sets."""
        size = self.chunk
        names = [r.name for r in self.refs]
        first, last = f0 // size, (f1 - 1) // size
        c_start, c_stop = self._span(first)[0], self._span(last)[1]
        chunks = {c: {n: self.caches[n].load(c) for n in names} for c in range(first, last + 1)}
        todo = [c for c, data in chunks.items() if any(d is None for d in data.values())]
        cached = len(chunks) - len(todo)
        from_cache = sum(d is not None for data in chunks.values() for d in data.values())
        self._done, self._total = 0, c_stop - c_start
        if cached:
            self._report(sum(stop - a for a, stop in (self._span(c) for c in chunks if c not in todo)))
        self._prepare_missing(chunks, todo)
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
        return Section({n: hs[n][sl] for n in names}, {n: st[n][sl] for n in names},
                       {n: inl[n][sl] for n in names}, occl, cached, from_cache)

    def precompute(self, numbers: Sequence[int]) -> int:
        """Compute the chunks ``numbers`` not in the cache yet and cache them; the number
        of chunk-reference pairs computed."""
        names = [r.name for r in self.refs]
        chunks = {c: {n: self.caches[n].load(c) for n in names} for c in sorted(set(numbers))}
        todo = [c for c, data in chunks.items() if any(d is None for d in data.values())]
        missing = sum(d is None for data in chunks.values() for d in data.values())
        self._done, self._total = 0, sum(b - a for a, b in map(self._span, todo))
        with _blas().limit(limits=1, user_api="blas"):
            self._prepare_missing(chunks, todo)
            for run in _runs(todo, 1):
                self._compute_run(run, chunks, 1 if self.workers == 1 else 0)
        return missing

    def _in_threads(self, runs: list[list[int]], chunks: dict[int, dict[str, Any]]) -> None:
        """Compute ``runs`` in a pool of threads (OpenCV and the decoder release Python's
        lock); the first error stops the others at their next frame and is raised.  OpenCV
        and each thread's decoder run one thread meanwhile, as BLAS does throughout
        (:meth:`run`): the threads are the parallelism, and the libraries' own threads
        waiting for work took the cores from them."""
        with opencv_threads(1), \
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
                missing = [self._prepared[r.name] for r in self.refs if chunks[c][r.name] is None]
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

    def _prepare_missing(self, chunks: dict[int, dict[str, Any]], todo: list[int]) -> None:
        """:meth:`_prepare` the references that a chunk of ``todo`` lacks."""
        self._prepare([r for r in self.refs if any(chunks[c][r.name] is None for c in todo)])

    def _prepare(self, refs: Sequence[Reference]) -> list[PreparedReference]:
        """The features of ``refs``, each computed once, before the job's threads need them."""
        for r in refs:
            if r.name not in self._prepared:
                t = time.perf_counter()
                self._prepared[r.name] = prepare_reference(r, self.cfg.tracker)
                self.prepare_s += time.perf_counter() - t
        return [self._prepared[r.name] for r in refs]

    def _span(self, c: int) -> tuple[int, int]:
        """First and stop frame of chunk ``c``."""
        return c * self.chunk, min((c + 1) * self.chunk, self.rec.frame_count)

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
        for r in self.refs:
            n = r.name
            if st[n][k - 1] == LOST or st[n][k] != LOST:
                continue
            ref = self._prepare([r])[0]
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
        res: ChunkResult = tracker.run_chunk(frames, start, count + ahead, on_frame,
                                             self._frame_gaze(start, count + ahead), core=count)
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

    def _frame_gaze(self, start: int, count: int) -> FrameGaze:
        """Each frame's gaze point from ``start`` on (``count`` frames, fewer at the
        video's end): the mean raw gaze of the confident samples nearest to it (NaN where
        there is none, or one is not finite), and that point undistorted."""
        raw = np.full((max(0, min(count, self.rec.frame_count - start)), 2), np.nan)
        for k in range(len(raw)):
            idx = self._confident_samples(start + k)
            if idx.size:
                raw[k] = self.rec.gaze.xy[idx].mean(axis=0)
        und = np.full_like(raw, np.nan)
        ok = np.isfinite(raw).all(axis=1)
        if ok.any():
            und[ok] = self.rec.camera.undistorted_from_raw(raw[ok], self.p)
        return FrameGaze(raw, und)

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
                s = patch_scores(gray, self.pyramids[name], h, self.lattice,
                                 g.xy[idx[on]], self.cfg.occlusion, motion,
                                 self.cfg.tracker.blur_shares)
                scores[name].append((idx[on], s))


Frames = Iterator[tuple[int, NDArray[np.uint8]]]


def _latest(scores: list[tuple[NDArray[np.intp], Array]]) -> tuple[NDArray[np.intp], Array]:
    """The occlusion scores of each sample, the latest where a frame was scored again
    (its homography moved by the tracker afterwards)."""
    if not scores:
        return np.zeros(0, np.intp), np.zeros(0)
    idx = np.concatenate([s[0] for s in scores])
    val = np.concatenate([s[1] for s in scores])
    last = len(idx) - 1 - np.unique(idx[::-1], return_index=True)[1]
    return idx[last], val[last]


@functools.cache
def _blas() -> ThreadpoolController:
    """The process's thread pools (BLAS's among them), looked up once: each lookup walks
    every loaded library (a few ms; twenty with OpenCV's and FFmpeg's first)."""
    return ThreadpoolController()


_OPENCV_LOCK = threading.Lock()
# while jobs hold OpenCV's threads: the count from before the first, then one entry a hold
_OPENCV_HOLDS: list[int] = []


@contextmanager
def opencv_threads(n: int) -> Iterator[None]:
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
