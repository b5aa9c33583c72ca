"""Scene frames for the page, as JPEG images: frame-exact, raw or undistorted.

A :class:`FrameSource` keeps its decoder where the last request left it: the next frame
(stepping, playing) is decoded on from there; any other frame is reached by the
library's exact seek (to the keyframe before it, then decoding forward).  Recently
served images are kept, so stepping back and forth costs nothing.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..recording import Recording
from ..video import VideoReader

__all__ = ["FrameSource"]

_AHEAD = 12
"""Frames decoded on rather than sought to (a short step forward is cheaper to decode)."""


class FrameSource:
    def __init__(self, rec: Recording, balance: float = 1.0, keep: int = 64, quality: int = 85):
        self.rec, self.quality, self.keep = rec, quality, keep
        self.lock = threading.Lock()
        self._reader: VideoReader | None = None
        self._frames: Iterator[tuple[int, NDArray[np.uint8]]] | None = None
        self._at = -1
        self._cache: OrderedDict[tuple[int, bool], bytes] = OrderedDict()
        self._maps: Any = None
        self.p = rec.camera.undistorted_camera_matrix(balance)

    def close(self) -> None:
        with self.lock:
            if self._reader is not None:
                self._reader.close()
            self._reader = self._frames = None

    def image(self, index: int, undistorted: bool = False) -> NDArray[np.uint8]:
        """Frame ``index`` (BGR), undistorted into the mapping's pinhole view if asked."""
        with self.lock:
            img = self._decode(index)
        if undistorted:
            if self._maps is None:
                self._maps = self.rec.camera.undistortion_maps(self.p)
            mx, my = self._maps
            img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return img

    def jpeg(self, index: int, undistorted: bool = False) -> bytes:
        key = (index, undistorted)
        with self.lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        ok, buf = cv2.imencode(".jpg", self.image(index, undistorted),
                               [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        data = buf.tobytes()
        with self.lock:
            self._cache[key] = data
            while len(self._cache) > self.keep:
                self._cache.popitem(last=False)
        return data

    def _decode(self, index: int) -> NDArray[np.uint8]:
        if not 0 <= index < self.rec.frame_count:
            raise IndexError(f"frame {index} is outside the video (0..{self.rec.frame_count - 1})")
        if self._reader is None:
            self._reader = VideoReader(self.rec.video_path)
        if self._frames is None or not self._at < index <= self._at + _AHEAD:
            self._frames = self._reader.frames(index, gray=False)
        for i, img in self._frames:
            self._at = i
            if i == index:
                return np.ascontiguousarray(img)
        self._frames = None
        raise IndexError(f"frame {index} could not be decoded")
