"""Device readers: one module per format, each registered as (name, sniff, read).

Readers are pure: a path in, a :class:`~gazemap.recording.Recording` out; they never
write, print or touch the network.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import FormatError, MissingFileError
from ..recording import Recording

__all__ = ["Reader", "register", "readers", "open_recording", "reopen"]


@dataclass(frozen=True)
class Reader:
    """A recording format: its name, a test whether a folder holds it (``sniff``), its reader,
    and a line describing it."""
    name: str
    sniff: Callable[[Path], bool]
    read: Callable[[Path], Recording]
    description: str


_REGISTRY: dict[str, Reader] = {}


def register(name: str, description: str) -> Callable[[type], type]:
    """Class decorator: a class with static ``sniff(path)`` and ``read(path)``."""

    def deco(cls: type) -> type:
        _REGISTRY[name] = Reader(name, cls.sniff, cls.read, description)  # type: ignore[attr-defined]
        return cls

    return deco


def readers() -> dict[str, Reader]:
    """Every known format by name, the built-in ones loaded first."""
    _load_builtin()
    return dict(_REGISTRY)


def _load_builtin() -> None:
    from . import eyerectoo, native, pupil_cloud, pupil_core, tobii  # noqa: F401


def open_recording(path: str | Path, format: str | None = None) -> Recording:
    """Read a recording folder, detecting its format unless ``format`` names one."""
    path = Path(path)
    if not path.exists():
        raise MissingFileError("recording not found", path)
    found = readers()
    if format is not None:
        if format not in found:
            raise FormatError(f"unknown format {format!r} (known: {', '.join(sorted(found))})")
        return found[format].read(path)
    for reader in found.values():
        if reader.sniff(path):
            return reader.read(path)
    raise FormatError(f"not a recording of any known format ({', '.join(sorted(found))})", path)


def reopen(run: dict, recording: str | Path | None = None, format: str | None = None) -> Recording:
    """The recording a mapping's ``run.json`` was made from: read again by the route it
    was read by (a recording folder, or a gaze table beside a video with its options), or
    from ``recording`` where given."""
    if recording is not None:
        return open_recording(recording, format)
    if run.get("generic"):
        from .generic import generic_from_run

        return generic_from_run(run["generic"])
    src = Path(run.get("recording", ""))
    if not str(run.get("recording", "")) or not src.exists():
        raise MissingFileError("recording not found (give --recording)", src)
    known = run.get("recording_format")
    return open_recording(src, known if known in readers() else None)
