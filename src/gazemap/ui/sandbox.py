"""The folders the workbench may read and write: those given on its command line.

Every path a request names is resolved (``..`` and symbolic links followed) and must
then lie inside one of them; anything else is refused, before it is opened.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["Sandbox", "OutsideError"]


class OutsideError(Exception):
    """A path that leads outside the folders opened."""


class Sandbox:
    """The folders the workbench may read and write: every path asked for is resolved and
    refused where it leads outside them (``..``, symbolic links)."""
    def __init__(self, roots: list[Path]):
        if not roots:
            raise ValueError("at least one folder is needed")
        self.roots = [Path(r).resolve() for r in roots]

    def resolve(self, path: str | Path) -> Path:
        """``path`` (absolute, or relative to the first folder) resolved, if inside."""
        p = Path(path).expanduser()
        full = (p if p.is_absolute() else self.roots[0] / p).resolve()
        if not any(full == r or r in full.parents for r in self.roots):
            raise OutsideError(f"{path}: outside the folders opened")
        return full

    def listing(self, path: str | Path | None) -> dict:
        """The sub-folders and files of ``path`` (the folders opened where None)."""
        if path in (None, ""):
            return {"path": "", "parent": None, "folders": [str(r) for r in self.roots], "files": []}
        folder = self.resolve(str(path))
        if not folder.is_dir():
            raise FileNotFoundError(f"{path}: not a folder")
        kids = sorted(folder.iterdir(), key=lambda p: p.name.lower())
        visible = [k for k in kids if not k.name.startswith(".")]
        parent = str(folder.parent) if folder not in self.roots else ""
        return {"path": str(folder), "parent": parent,
                "folders": [str(k) for k in visible if k.is_dir() and self._inside(k)],
                "files": [str(k) for k in visible if k.is_file() and self._inside(k)]}

    def _inside(self, path: Path) -> bool:
        try:
            self.resolve(path)
        except OutsideError:
            return False
        return True
