"""A persistent cache of per-frame registration results.

Entries are keyed by the video's content, the references, the gaze samples (the
occlusion checks read them), the camera and every setting; each work chunk is one
``.npz`` file, so a later run over another section or with other AOIs reuses what was
computed.  Location: ``$GAZEMAP_CACHE_DIR``, else ``~/.cache/gazemap``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_file

__all__ = ["default_cache_dir", "fingerprint_file", "ChunkCache"]

CACHE_VERSION = 1


def default_cache_dir() -> Path:
    """The cache folder: ``$GAZEMAP_CACHE_DIR``, else ``~/.cache/gazemap``."""
    env = os.environ.get("GAZEMAP_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "gazemap"


def fingerprint_file(path: Path, block: int = 1 << 16, samples: int = 32) -> str:
    """Hash of a file's size and of blocks spread over its whole content."""
    size = path.stat().st_size
    h = hashlib.sha256(str(size).encode())
    with path.open("rb") as f:
        for i in range(samples):
            f.seek(int(i * max(0, size - block) / max(1, samples - 1)))
            h.update(f.read(block))
    return h.hexdigest()


def digest(*parts: Any) -> str:
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(str(part.shape).encode() + str(part.dtype).encode())
            h.update(np.ascontiguousarray(part).tobytes())
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode())
    return h.hexdigest()


class ChunkCache:
    """Per-chunk registration results of one cache key, one ``.npz`` file per chunk; with no
    folder (``root`` None) it keeps nothing."""
    def __init__(self, root: Path | None, key: str):
        self.folder = None if root is None else Path(root) / key[:32]

    def load(self, chunk: int) -> dict[str, np.ndarray] | None:
        """The arrays kept for chunk ``chunk``, or None where there are none or the file is
        damaged (it is then computed again)."""
        if self.folder is None:
            return None
        path = self.folder / f"chunk_{chunk:06d}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError):
            return None  # a damaged entry is recomputed

    def save(self, chunk: int, arrays: dict[str, np.ndarray]) -> None:
        """Keep the arrays of chunk ``chunk``, written through a temporary name."""
        if self.folder is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"chunk_{chunk:06d}.npz"
        with atomic_file(path) as tmp:
            with tmp.open("wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy 2 stubs take the first key as allow_pickle
