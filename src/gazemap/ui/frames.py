"""Scene frames for the page, as JPEG images: frame-exact, raw or undistorted.

A :class:`FrameSource` keeps its decoder where the last request left it: the next frame
(stepping, playing) is decoded on from there; any other frame is reached by exact
seeking (to the keyframe before it, then decoding forward).  Where the video's
keyframes lie far apart, the page's images come from a scrubbing copy
(:mod:`~gazemap.ui.proxy`) once it is made, which makes a jump cost a few decoded
frames.  :meth:`FrameSource.image` always decodes the original (keyframes taken as
references are cut from it).  Recently served images are kept, so stepping back and
forth costs nothing.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..recording import Recording
from ..video import VideoReader
from .proxy import ScrubCopy

__all__ = ["FrameSource"]

_AHEAD = 12
"""Frames decoded on rather than sought to (a short step forward is cheaper to decode)."""


class _Decoder:
    """One video's reader and where its decoding stands."""

    def __init__(self, reader: VideoReader):
        self.reader = reader
        self.frames: Iterator[tuple[int, NDArray[np.uint8]]] | None = None
        self.at = -1

    def decode(self, index: int) -> NDArray[np.uint8]:
        if self.frames is None or not self.at < index <= self.at + _AHEAD:
            self.frames = self.reader.frames(index, gray=False)
        for i, img in self.frames:
            self.at = i
            if i == index:
                return np.ascontiguousarray(img)
        self.frames = None
        raise IndexError(f"frame {index} could not be decoded")


class FrameSource:
    """Frames of one recording; ``scrub_folder`` (the project folder) lets it make and
    use a scrubbing copy of the video there."""

    def __init__(self, rec: Recording, balance: float = 1.0, keep: int = 64, quality: int = 85,
                 scrub_folder: Path | None = None):
        self.rec, self.quality, self.keep = rec, quality, keep
        self.lock = threading.Lock()
        self._original: _Decoder | None = None
        self._copy: _Decoder | None = None
        self._cache: OrderedDict[tuple[int, bool], bytes] = OrderedDict()
        self._maps: Any = None
        self.p = rec.camera.undistorted_camera_matrix(balance)
        self.scrub = ScrubCopy(rec.video_path, scrub_folder, rec.frame_count) if scrub_folder else None

    def close(self) -> None:
        """Stop making the scrubbing copy and close the decoders."""
        if self.scrub is not None:
            self.scrub.close()
        with self.lock:
            for dec in (self._original, self._copy):
                if dec is not None:
                    dec.reader.close()
            self._original = self._copy = None

    def scrub_status(self) -> dict[str, Any]:
        """How far the scrubbing copy is (``state``: building, ready, not needed, failed)."""
        return self.scrub.status() if self.scrub else {"state": "not needed", "done": 0,
                                                        "total": self.rec.frame_count, "error": ""}

    def image(self, index: int, undistorted: bool = False) -> NDArray[np.uint8]:
        """Frame ``index`` of the original video (BGR), undistorted into the mapping's
        pinhole view if asked."""
        return self._shown(self._decode(index, from_copy=False), undistorted)

    def jpeg(self, index: int, undistorted: bool = False) -> bytes:
        """Frame ``index`` as the page shows it (from the scrubbing copy once made)."""
        key = (index, undistorted)
        with self.lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        img = self._shown(self._decode(index, from_copy=True), undistorted)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        data = buf.tobytes()
        with self.lock:
            self._cache[key] = data
            while len(self._cache) > self.keep:
                self._cache.popitem(last=False)
        return data

    def _shown(self, img: NDArray[np.uint8], undistorted: bool) -> NDArray[np.uint8]:
        if not undistorted:
            return img
        if self._maps is None:
            self._maps = self.rec.camera.undistortion_maps(self.p)
        mx, my = self._maps
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def _decode(self, index: int, from_copy: bool) -> NDArray[np.uint8]:
        if not 0 <= index < self.rec.frame_count:
            raise IndexError(f"frame {index} is outside the video (0..{self.rec.frame_count - 1})")
        with self.lock:
            if from_copy and self._copy is None and self.scrub is not None:
                reader = self.scrub.reader()
                self._copy = _Decoder(reader) if reader is not None else None
            if from_copy and self._copy is not None:
                return self._copy.decode(index)
            if self._original is None:
                self._original = _Decoder(VideoReader(self.rec.video_path))
            return self._original.decode(index)
