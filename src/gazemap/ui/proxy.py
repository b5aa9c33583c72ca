"""A scrubbing copy of a scene video: the same frames in the same order, re-encoded with
a keyframe every :data:`GOP` frames, so that the page reaches any frame by decoding a
handful of frames instead of up to a whole group of pictures.

Exact seeking lands on the keyframe before a frame and decodes forward from there.
Device and synthetic videos put 50 to 250 frames between keyframes, so a frame not seen
yet costs the decoding of up to that many; from the copy, at most eight.  The copy
is lossy (H.264 at :data:`CRF`, no B-frames, tuned for fast decoding) and serves only what the page shows: a
keyframe taken as a reference is always cut from the original video.

The copy is made in a background thread at a lower CPU priority, under the project
folder's ``.gazemap_scrub/``, named by the video's path, size and modification time; it
is written under a temporary name, renamed when whole, and used only once its frame
count matches the original's.  Until then, and where the original already has short
groups of pictures, frames come from the original.
"""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path
from typing import Any

from ..errors import GazemapError
from ..ownership import owned_file
from ..video import VideoReader, VideoWriter, probe

__all__ = ["GOP", "CRF", "FOLDER", "ScrubCopy"]

GOP = 8
"""Frames from one keyframe of the copy to the next."""
CRF = 23
"""x264's constant rate factor of the copy (lower is closer to the original, larger)."""
NEEDED_ABOVE = 2 * GOP
"""A copy is made only where the original's longest group of pictures is longer (frames)."""
FOLDER = ".gazemap_scrub"
"""Where copies live, under the project folder."""
_NICE = 10
"""How much lower the copying thread's CPU priority is (Linux nice steps)."""


def _name(video: Path) -> str:
    stat = video.stat()
    key = f"{video.resolve()}|{stat.st_size}|{stat.st_mtime_ns}"
    return f"{video.stem}-{hashlib.sha256(key.encode()).hexdigest()[:12]}.mp4"


class ScrubCopy:
    """The scrubbing copy of one video: ``state`` is ``building``, ``ready``,
    ``not needed`` or ``failed`` (with ``error``); ``done`` of ``total`` frames copied."""

    def __init__(self, video: Path, folder: Path, frame_count: int):
        self.video, self.total, self.done = Path(video), frame_count, 0
        self.path = Path(folder) / FOLDER / _name(self.video)
        self.state, self.error = "building", ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"scrub {self.video.name}", daemon=True)
        self._thread.start()

    def status(self) -> dict[str, Any]:
        """The copy's state (making, ready, failed or not needed), frames done and to do, and
        its error."""
        return {"state": self.state, "done": self.done, "total": self.total, "error": self.error}

    def reader(self) -> VideoReader | None:
        """A reader of the copy, or None while there is no whole copy."""
        return VideoReader(self.path) if self.state == "ready" else None

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the copying to end; True if it did within ``timeout`` seconds."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def close(self) -> None:
        """Stop copying (a half-made copy is removed) and wait for the thread to end."""
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), _NICE)
        except (AttributeError, OSError):
            pass  # no per-thread priority here: the copy competes as an equal
        try:
            self.state = self._make()
        except (GazemapError, OSError, ValueError) as exc:
            self.state, self.error = "failed", str(exc)

    def _make(self) -> str:
        source = probe(self.video)
        if source.longest_gop <= NEEDED_ABOVE:
            return "not needed"
        if self.path.is_file() and self._whole():
            self.done = self.total
            return "ready"
        for left in self.path.parent.glob(f".{self.path.name}.*.part.mp4"):
            left.unlink(missing_ok=True)  # a copy cut short when the server was killed
        with owned_file(self.path, "ui", suffix=".part.mp4") as tmp:
            self._copy(tmp, source.width, source.height)
            if self._stop.is_set():
                raise ValueError("stopped before the copy was whole")
        if not self._whole():
            self.path.unlink(missing_ok=True)
            return "failed"
        return "ready"

    def _copy(self, tmp: Path, width: int, height: int) -> None:
        # fastdecode (no CABAC, no deblocking) and slices that decode in parallel: a
        # frame of the copy decodes several times faster than with x264's defaults
        options = {"g": str(GOP), "keyint_min": str(GOP), "sc_threshold": "0", "bf": "0",
                   "tune": "fastdecode", "slices": "4"}
        with VideoReader(self.video) as reader, \
                VideoWriter(tmp, width, height, fps=25.0, crf=CRF, options=options) as writer:
            for i, image in reader.frames(gray=False):
                if self._stop.is_set():
                    return
                writer.write(image)
                self.done = i + 1

    def _whole(self) -> bool:
        try:
            return probe(self.path).frame_count == self.total
        except GazemapError:
            return False
