"""Exceptions raised by gazemap.

Hierarchy::

    GazemapError                 base of everything gazemap raises on purpose
    ├── InputError               a user-supplied file or value is unusable
    │   ├── MissingFileError     a required file does not exist
    │   ├── FormatError          a file exists but its content is malformed
    │   │                        (wrong/missing columns, NaN, truncated, undecodable)
    │   └── ConsistencyError     files are fine alone but contradict each other
    │                            (timestamps out of order, video shorter than its
    │                            timestamps, camera size that does not fit the video)
    ├── ConfigError              an option or parameter is out of range
    └── CancelledError           a long job was stopped by the user

Every error carries the offending ``path`` (or ``None``) and a ``problem``; its
``str`` is a single line ``"<path>: <problem>"`` that the CLI prints before exiting
with status 2.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "GazemapError",
    "InputError",
    "MissingFileError",
    "FormatError",
    "ConsistencyError",
    "ConfigError",
    "CancelledError",
]


class GazemapError(Exception):
    """Base class: a problem gazemap can explain in one line."""

    def __init__(self, problem: str, path: str | Path | None = None) -> None:
        self.problem = problem
        self.path = None if path is None else Path(path)
        super().__init__(str(self))

    def __str__(self) -> str:
        return self.problem if self.path is None else f"{self.path}: {self.problem}"


class InputError(GazemapError):
    """A user-supplied file or value cannot be used."""


class MissingFileError(InputError):
    """A required file does not exist."""


class FormatError(InputError):
    """A file's content is malformed."""


class ConsistencyError(InputError):
    """Inputs contradict each other or are not in the required order."""


class ConfigError(GazemapError):
    """An option or parameter is out of its allowed range."""


class CancelledError(GazemapError):
    """A job was cancelled; nothing half-written is left behind."""
