"""Reference images: a photo of an object, or the undistorted keyframe of the video."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError, FormatError, MissingFileError
from .geometry import box_corners, image_corners
from .recording import Recording
from .video import VideoReader

__all__ = ["Reference", "load_reference", "keyframe_reference"]


@dataclass(frozen=True)
class Reference:
    """A reference image; ``mask`` (uint8, 255 = usable) limits where features are taken."""

    name: str
    image: NDArray[np.uint8] = field(repr=False)  # BGR
    mask: NDArray[np.uint8] | None = field(default=None, repr=False)
    path: Path | None = None

    @property
    def size(self) -> tuple[int, int]:
        """Width and height of the reference image (px)."""
        return int(self.image.shape[1]), int(self.image.shape[0])

    @property
    def region(self) -> NDArray[np.floating]:
        """Corners (4, 2; TL TR BR BL, reference px) of the box around the mask (the whole
        image without one): a keyframe's region of interest is what must be in view and
        what its homographies are measured on, not the whole keyframe."""
        if self.mask is None or not self.mask.any():
            return image_corners(self.size)
        ys, xs = np.nonzero(self.mask)
        return box_corners(xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5)

    @property
    def gray(self) -> NDArray[np.uint8]:
        """The reference in grey levels."""
        return cv2.cvtColor(self.image, cv2.COLOR_BGR2GRAY) if self.image.ndim == 3 else self.image


def load_reference(path: str | Path, name: str | None = None) -> Reference:
    """A reference from an image file, named ``name`` or after the file; a missing, unreadable
    or tiny image raises an error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("reference image not found", path)
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FormatError("not a readable image", path)
    if min(image.shape[:2]) < 16:
        raise FormatError(f"image is too small ({image.shape[1]}x{image.shape[0]})", path)
    return Reference(name or path.stem, image, None, path)


def keyframe_reference(rec: Recording, frame: int, p: NDArray[np.floating]) -> Reference:
    """The undistorted frame ``frame`` (pinhole view ``p``) as a reference; its mask
    excludes the black border the undistortion leaves."""
    if not 0 <= frame < rec.frame_count:
        raise ConfigError(f"keyframe {frame} is outside the video (0..{rec.frame_count - 1})")
    with VideoReader(rec.video_path) as reader:
        raw = reader.read(frame, gray=False)
    mx, my = rec.camera.undistortion_maps(p)
    image = cv2.remap(raw, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    valid = cv2.remap(np.full(raw.shape[:2], 255, np.uint8), mx, my, cv2.INTER_NEAREST,
                      borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.erode(valid, np.ones((15, 15), np.uint8))
    return Reference(f"keyframe_{frame}", image, mask)
