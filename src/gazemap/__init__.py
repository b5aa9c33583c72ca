"""gazemap: map gaze from head-mounted eye-tracker scene videos onto reference images
and areas of interest."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .camera import CameraModel
from .errors import GazemapError
from .readers import open_recording
from .recording import Gaze, Recording

try:
    __version__ = version("gazemap")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = [
    "CameraModel",
    "Gaze",
    "GazemapError",
    "Recording",
    "open_recording",
    "__version__",
]
