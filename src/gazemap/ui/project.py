"""The workbench's project: one JSON file in the folder the user opened, holding the
recordings, their references (photos, or one keyframe), AOIs, settings, where each
result is and what was on screen; saved after every change, so that closing the browser
or the server and opening the folder again finds everything as it was.

::

    gazemap_project.json
      {"version": 1, "view": {"recording": "r1", "frame": 120},
       "recordings": [{"id": "r1", "name": "p01", "path": "...", "format": null,
                       "references": [{"name": "poster", "kind": "photo", "path": "..."},
                                      ... or one {"name": "keyframe_120", "kind": "keyframe", "frame": 120}],
                       "aois": {"poster": [{"name": "title", "corners": [[x, y] x 4]}]},
                       "occlusion": "auto", "output": "outputs/p01"},
                      {"id": "r2", "name": "p02_gaze", "path": ".../p02_gaze.tsv", "format": "generic",
                       "generic": {"gaze": "...", "video": "...", "columns": {...}, "offset": -92.458, ...},
                       ...}]}

A gaze table beside a video keeps how it is read (``generic``: the options of
``gazemap map --gaze ... --video ...``, its clock offset among them).  AOI corners
are reference pixels (undistorted keyframe pixels for a keyframe).
"""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path
from typing import Any

from .._io import read_json
from ..errors import ConfigError, FormatError
from ..ownership import owned_file

__all__ = ["PROJECT", "Project"]

PROJECT = "gazemap_project.json"
_NAME = re.compile(r"[^A-Za-z0-9._-]+")


class Project:
    """A project file and the lock its changes take (requests come from many threads)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder).resolve()
        self.path = self.folder / PROJECT
        self.lock = threading.RLock()
        self.data: dict[str, Any] = {"version": 1, "view": {}, "recordings": []}
        if self.path.is_file():
            data = read_json(self.path)
            if not isinstance(data, dict) or not isinstance(data.get("recordings"), list):
                raise FormatError("is not a gazemap project file", self.path)
            self.data = data

    def save(self) -> None:
        """Write the project file, through a temporary name."""
        with self.lock, owned_file(self.path, "ui") as tmp:
            tmp.write_text(json.dumps(self.data, indent=1) + "\n")

    def recording(self, rid: str) -> dict[str, Any]:
        """The project's entry of recording ``rid`` (KeyError where there is none)."""
        for rec in self.data["recordings"]:
            if rec["id"] == rid:
                return rec
        raise KeyError(rid)

    def add_recording(self, path: Path, fmt: str | None,
                      generic: dict[str, Any] | None = None) -> dict[str, Any]:
        """Add the recording at ``path`` (read as format ``fmt``, None: found out; or, with
        ``generic``, the gaze table ``path`` beside a video, read by those options) under a
        name of its own, and save; one added before is returned as it is."""
        with self.lock:
            for rec in self.data["recordings"]:
                if rec["path"] == str(path):
                    return rec
            ids = {r["id"] for r in self.data["recordings"]}
            names = {r["name"] for r in self.data["recordings"]}
            rid = next(f"r{k}" for k in range(1, len(ids) + 2) if f"r{k}" not in ids)
            name = safe_name(path.stem if generic else path.name) or rid
            while name in names:
                name = f"{name}_{rid}"
            rec = {"id": rid, "name": name, "path": str(path), "format": fmt, "references": [],
                   "aois": {}, "occlusion": "auto", "output": f"outputs/{name}"}
            if generic is not None:
                rec["generic"] = generic
            self.data["recordings"].append(rec)
            self.save()
            return rec

    def update(self, rid: str, **fields: Any) -> dict[str, Any]:
        """Set ``fields`` of recording ``rid``'s entry, and save."""
        with self.lock:
            rec = self.recording(rid)
            rec.update(fields)
            self.save()
            return rec

    def remove_recording(self, rid: str) -> None:
        """Take recording ``rid`` out of the project (its files stay), and save."""
        with self.lock:
            self.data["recordings"] = [r for r in self.data["recordings"] if r["id"] != rid]
            self.save()

    def add_reference(self, rid: str, entry: dict[str, Any]) -> dict[str, Any]:
        """Add a reference (a photo or one keyframe, never both) to recording ``rid``, and
        save; a second of the same name is refused."""
        with self.lock:
            rec = self.recording(rid)
            kinds = {r["kind"] for r in rec["references"]}
            if entry["kind"] == "keyframe" and kinds:
                raise ConfigError("a recording maps onto reference photos or one keyframe: remove "
                                  "its references first")
            if entry["kind"] == "photo" and "keyframe" in kinds:
                raise ConfigError("this recording maps onto its keyframe: remove it first")
            if any(r["name"] == entry["name"] for r in rec["references"]):
                raise ConfigError(f"the recording has a reference named {entry['name']!r} already")
            rec["references"].append(entry)
            self.save()
            return entry

    def remove_reference(self, rid: str, name: str) -> None:
        """Take reference ``name`` and its AOIs out of recording ``rid``, and save."""
        with self.lock:
            rec = self.recording(rid)
            rec["references"] = [r for r in rec["references"] if r["name"] != name]
            rec["aois"].pop(name, None)
            self.save()

    def set_aois(self, rid: str, reference: str, aois: list[dict[str, Any]]) -> None:
        """Set the AOIs of ``reference`` of recording ``rid``, and save."""
        with self.lock:
            rec = self.recording(rid)
            if not any(r["name"] == reference for r in rec["references"]):
                raise ConfigError(f"the recording has no reference named {reference!r}")
            rec["aois"][reference] = aois
            self.save()

    def set_view(self, view: dict[str, Any]) -> None:
        """Keep what the page was showing (recording, frame, panel), and save."""
        with self.lock:
            self.data["view"] = view
            self.save()

    def output(self, rid: str) -> Path:
        """The output folder of recording ``rid``, inside the project's folder."""
        return self.folder / self.recording(rid)["output"]


def safe_name(text: str) -> str:
    """``text`` as a name for files and folders: letters, digits, '.', '_', '-'."""
    return _NAME.sub("_", text).strip("._")
