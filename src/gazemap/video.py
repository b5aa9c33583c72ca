"""Video access with PyAV: probing, sequential decoding, exact seeking, writing, and
alignment of sample times to frame times.

Frame ``i`` is the i-th frame in presentation order.  Grayscale frames are the
decoder's luma plane viewed in place (no copy) where the pixel format has one; the
array stays valid while you hold it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from numpy.typing import NDArray

from .errors import FormatError, MissingFileError

__all__ = [
    "VideoInfo",
    "VideoReader",
    "VideoWriter",
    "probe",
    "bracket",
    "nearest",
]

_LUMA_FORMATS = {"yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p",
                 "nv12", "nv21", "gray"}


@dataclass(frozen=True)
class VideoInfo:
    """What a video holds, read by demuxing (no decoding)."""

    path: Path
    width: int
    height: int
    frame_count: int
    pts: NDArray[np.int64]
    """Presentation time stamps of every frame, ascending, in ``time_base`` units."""
    time_base: Fraction
    codec: str
    keyframes: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    """Indices of the frames a decoder can start from (seeking lands on the one before)."""

    @property
    def longest_gop(self) -> int:
        """Most frames decoded to reach any frame from the keyframe before it."""
        if len(self.keyframes) == 0:
            return self.frame_count
        return int(np.diff(np.append(self.keyframes, self.frame_count)).max())

    @property
    def frame_times(self) -> NDArray[np.float64]:
        """Presentation times in seconds."""
        return self.pts.astype(np.float64) * float(self.time_base)

    @property
    def fps(self) -> float:
        """Mean frames per second over the video's frame times (0 for a single frame)."""
        t = self.frame_times
        return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 0.0


def _open(path: Path) -> Any:
    if not path.is_file():
        raise MissingFileError("video file not found", path)
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot open video ({exc.__class__.__name__})", path) from None
    if not container.streams.video:
        container.close()
        raise FormatError("file has no video stream", path)
    return container


def probe(path: str | Path) -> VideoInfo:
    """Demux the whole file once to list every frame's presentation time."""
    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        pts: list[int] = []
        key_pts: list[int] = []
        try:
            for packet in container.demux(stream):
                if packet.size and packet.pts is not None:
                    pts.append(packet.pts)
                    if packet.is_keyframe:
                        key_pts.append(packet.pts)
        except av.error.FFmpegError as exc:
            raise FormatError(f"video is damaged ({exc.__class__.__name__})", path) from None
        ctx = stream.codec_context
        ordered = np.sort(np.asarray(pts, dtype=np.int64))
        keyframes = np.searchsorted(ordered, np.asarray(key_pts, dtype=np.int64)).astype(np.int64)
        info = VideoInfo(path, int(ctx.width), int(ctx.height), len(pts), ordered,
                         Fraction(stream.time_base), str(ctx.name), np.unique(keyframes))
    finally:
        container.close()
    if info.frame_count == 0 or info.width == 0:
        raise FormatError("video has no decodable frames", path)
    return info


def _gray(frame: Any) -> NDArray[np.uint8]:
    if frame.format.name in _LUMA_FORMATS:
        plane = frame.planes[0]
        buf = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
        return buf[:, : frame.width]
    return np.asarray(frame.to_ndarray(format="gray"))


class VideoReader:
    """Decode frames of one video; use as a context manager.

    Parameters
    ----------
    path : path of the video file
    info : a VideoInfo from :func:`probe`, to skip probing again
    threads : decoder threads (0 lets FFmpeg choose)
    """

    def __init__(self, path: str | Path, info: VideoInfo | None = None, threads: int = 0):
        self.path = Path(path)
        self.info = info or probe(self.path)
        self._container = _open(self.path)
        self._stream = self._container.streams.video[0]
        self._stream.thread_type = "AUTO"
        self._stream.codec_context.thread_count = threads

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the video file."""
        self._container.close()

    def _decoded(self) -> Iterator[Any]:
        try:
            yield from self._container.decode(self._stream)
        except av.error.FFmpegError as exc:
            raise FormatError(f"video is damaged ({exc.__class__.__name__})", self.path) from None

    def _index_of(self, frame: Any, fallback: int) -> int:
        if frame.pts is None:
            return fallback
        return int(np.searchsorted(self.info.pts, frame.pts))

    def frames(
        self, start: int = 0, stop: int | None = None, gray: bool = True
    ) -> Iterator[tuple[int, NDArray[np.uint8]]]:
        """Yield ``(index, image)`` for frames ``start <= index < stop`` in order.

        Gray images are (H, W) uint8 luma views; colour images are (H, W, 3) BGR.
        """
        stop = self.info.frame_count if stop is None else min(stop, self.info.frame_count)
        if start >= stop:
            return
        if start > 0:
            self._seek(start)
        else:
            self._container.seek(0)
        count = start
        for frame in self._decoded():
            index = self._index_of(frame, count)
            count = index + 1
            if index < start:
                continue
            if index >= stop:
                break
            yield index, (_gray(frame) if gray else frame.to_ndarray(format="bgr24"))

    def read(self, index: int, gray: bool = True) -> NDArray[np.uint8]:
        """Frame ``index`` exactly (seek to the keyframe before it, decode forward)."""
        if not 0 <= index < self.info.frame_count:
            raise IndexError(f"frame {index} out of range 0..{self.info.frame_count - 1}")
        for i, image in self.frames(index, index + 1, gray=gray):
            if i == index:
                return image.copy()
        raise FormatError(f"frame {index} could not be decoded", self.path)

    def _seek(self, index: int) -> None:
        target = int(self.info.pts[index])
        self._container.seek(target, backward=True, any_frame=False, stream=self._stream)


class VideoWriter:
    """Write BGR or gray frames to an H.264 (or other FFmpeg) video.

    ``times`` passed to :meth:`write` become presentation times (seconds from the
    first frame, on a 1/90000 s clock); without them frames are spaced at ``fps``.
    ``options`` are further encoder options (FFmpeg's names, as strings).
    """

    def __init__(self, path: str | Path, width: int, height: int, fps: float = 30.0,
                 codec: str = "libx264", crf: int = 20, preset: str = "veryfast",
                 options: dict[str, str] | None = None):
        self.path = Path(path)
        self._container: Any = av.open(str(self.path), "w")
        stream: Any = self._container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        stream.width, stream.height = width, height
        stream.pix_fmt = "yuv420p"
        # the encoder counts time in the stream's units too: at 1/fps, frames closer than
        # a frame interval (Neon's first two, 12.6 ms apart) got one time and the muxer
        # refused the second
        stream.time_base = stream.codec_context.time_base = Fraction(1, 90000)
        if codec == "libx264":
            stream.options = {"crf": str(crf), "preset": preset, **(options or {})}
        self._stream = stream
        self._fps = fps
        self._count = 0
        self._last_pts = 0

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, image: NDArray[np.uint8], time: float | None = None) -> None:
        """Add ``image`` (grey or BGR) at ``time`` (s; None: the next frame at the writer's
        rate); times closer than the 90 kHz clock's tick are spread by a tick."""
        fmt = "gray" if image.ndim == 2 else "bgr24"
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format=fmt)
        t = self._count / self._fps if time is None else time
        pts = int(round(t * 90000))
        if self._count and pts <= self._last_pts:  # times closer than the clock's tick
            pts = self._last_pts + 1
        frame.pts = self._last_pts = pts
        frame.time_base = Fraction(1, 90000)
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self._count += 1

    def close(self) -> None:
        """Flush the encoder and close the file."""
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None


# ---------------------------------------------------------------------- time alignment
def bracket(
    frame_times: NDArray[np.floating], t: NDArray[np.floating]
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    """The frames around each time: ``(i0, i1, w)`` with ``t = (1-w) T[i0] + w T[i1]``.

    Times before the first or after the last frame are clamped to it (``i0 == i1``,
    ``w = 0``); use :func:`nearest` with a tolerance to find such samples.
    """
    ft = np.asarray(frame_times, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    i1 = np.clip(np.searchsorted(ft, t, side="right"), 1, len(ft) - 1)
    i0 = i1 - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        w = (t - ft[i0]) / (ft[i1] - ft[i0])
    before, after = t <= ft[0], t >= ft[-1]
    i1 = np.where(before, 0, np.where(after, len(ft) - 1, i1))
    i0 = np.where(before, 0, np.where(after, len(ft) - 1, i0))
    w = np.where(before | after, 0.0, np.clip(w, 0.0, 1.0))
    return i0, i1, w


def nearest(
    frame_times: NDArray[np.floating], t: NDArray[np.floating], tolerance: float = np.inf
) -> NDArray[np.intp]:
    """Index of the nearest frame for each time, or -1 where it is farther than
    ``tolerance`` seconds.  Ties go to the earlier frame."""
    i0, i1, w = bracket(frame_times, t)
    idx = np.where(w > 0.5, i1, i0)
    ft = np.asarray(frame_times, dtype=np.float64)
    far = np.abs(ft[idx] - np.asarray(t, dtype=np.float64)) > tolerance
    return np.where(far, -1, idx)
