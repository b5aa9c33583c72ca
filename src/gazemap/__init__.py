"""gazemap: map gaze from head-mounted eye-tracker scene videos onto reference images
and areas of interest."""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from .camera import CameraModel
from .errors import GazemapError
from .readers import open_recording
from .recording import Gaze, Recording

try:
    __version__ = version("gazemap")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

# The mapping API is loaded on first use, so that ``import gazemap`` (readers, camera)
# stays light for tools that only read recordings.
_LAZY = {
    "map_recording": "gazemap.mapping", "map_keyframe": "gazemap.mapping",
    "MapConfig": "gazemap.mapping", "MappingResult": "gazemap.mapping",
    "load_aois": "gazemap.mapping", "load_reference": "gazemap.references",
}

__all__ = [
    "CameraModel",
    "Gaze",
    "GazemapError",
    "MapConfig",
    "MappingResult",
    "Recording",
    "load_aois",
    "load_reference",
    "map_keyframe",
    "map_recording",
    "open_recording",
    "__version__",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'gazemap' has no attribute {name!r}")
    return getattr(import_module(_LAZY[name]), name)
