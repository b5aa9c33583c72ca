"""A study file (TOML): which recordings to map onto which references, with what.

A minimal study is two lines; paths are relative to the study file, globs allowed::

    recordings = ["rec/*"]
    references = ["refs/*.png"]

Every key, with its default:

=================  =========================================================================
``recordings``     recording folders (any format the readers read), paths or globs
``references``     reference images, paths or globs
``aois``           an AOIs file (reference pixels); "" = each reference whole
``format``         a reader's name ("" = detected per recording)
``method``         ``anchor`` (each frame registered to the references) or ``chain``
                   (the thesis's: frame to frame onto a keyframe; needs ``keyframe``)
``occlusion``      ``auto`` or ``off`` (as ``gazemap map --occlusion``)
``fixations``      ``ivt`` or ``idt``
``exports``        table formats written per recording: ``csv``, ``parquet``, ``eyetrace``
``report``         an HTML report per recording and one for the study (true)
``task_frames``    frames of video registered by one task (300: two work chunks)
``[tracker]``      settings of :class:`~gazemap.tracking.config.TrackerConfig` by name
=================  =========================================================================

``[recording.NAME]`` tables override any of ``references``, ``aois``, ``format``,
``occlusion`` and ``fixations`` for the recording named NAME (its folder's name), and
add ``start`` and ``end`` (seconds from its first frame: the section to map),
``keyframe`` (a frame number: map onto that undistorted frame instead of reference
images, its AOIs in raw pixels of the frame, as ``gazemap map --keyframe``), ``method``
and ``skip = true``.  A table whose recording the globs do not list defines one: by
``path``, or by the gaze table route of ``gazemap map --gaze``: ``gaze``, ``video`` and
optionally ``camera``, ``columns`` (``"time=t,x=gx,y=gy"``), ``time_unit``, ``coords``,
``origin``, ``offset``.

Errors name the study file, the line and the key.
"""

from __future__ import annotations

import glob
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ConfigError, FormatError, MissingFileError
from ..tracking.config import TrackerConfig

__all__ = ["Study", "RecordingPlan", "read_study", "EXPORTS"]

EXPORTS = ("csv", "parquet", "eyetrace")
_TOP = {"recordings": list, "references": list, "aois": str, "format": str, "method": str, "occlusion": str,
        "fixations": str, "exports": list, "report": bool, "task_frames": int, "tracker": dict,
        "recording": dict}
_OVERRIDES = {"references": list, "aois": str, "format": str, "method": str, "occlusion": str,
              "fixations": str, "start": float, "end": float, "keyframe": int, "skip": bool, "path": str}
_GENERIC = {"gaze": str, "video": str, "camera": str, "columns": str, "time_unit": str,
            "coords": str, "origin": str, "offset": float}
_CHOICES = {"occlusion": ("auto", "off"), "fixations": ("ivt", "idt"), "method": ("anchor", "chain")}


@dataclass(frozen=True)
class RecordingPlan:
    """One recording of a study and how to map it."""

    name: str
    route: dict[str, Any]
    """How to read it: ``{"path": ..., "format": ...}`` or ``{"generic": {...}}``
    (:class:`~gazemap.readers.generic.GenericOptions`' fields)."""
    references: tuple[str, ...]
    aois: str = ""
    occlusion: str = "auto"
    fixations: str = "ivt"
    start: float | None = None
    end: float | None = None
    keyframe: int | None = None
    """Map onto this undistorted frame (its AOIs in raw frame pixels) instead of references."""
    method: str = "anchor"


@dataclass(frozen=True)
class Study:
    """A study as its file describes it (:func:`read_study`): its recordings, the tracker
    settings shared by all, the exports and report to make, and the frames per task."""
    path: Path
    recordings: tuple[RecordingPlan, ...]
    tracker: dict[str, Any] = field(default_factory=dict)
    exports: tuple[str, ...] = ()
    report: bool = True
    task_frames: int = 300


class _Lines:
    """Where a key stands in the study file's text, for error messages."""

    def __init__(self, text: str):
        self.text = text.splitlines()

    def of(self, table: str, key: str) -> int | None:
        current = ""
        for n, line in enumerate(self.text, 1):
            s = line.strip()
            head = re.match(r"^\[+\s*([^\]]+?)\s*\]+", s)
            if head:
                current = re.sub(r"\s*\.\s*", ".", head.group(1)).replace('"', "").replace("'", "")
                if current == f"{table}.{key}".strip(".") or (not table and current == key):
                    return n
                continue
            if current == table and re.match(rf"^[\"']?{re.escape(key)}[\"']?\s*=", s):
                return n
        return None


class _Reader:
    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, _Lines(text)

    def fail(self, table: str, key: str, problem: str) -> ConfigError:
        line = self.lines.of(table, key)
        where = f"line {line}: " if line else ""
        return ConfigError(f"{where}{'.'.join(p for p in (table, key) if p)}: {problem}", self.path)

    def typed(self, table: str, data: dict[str, Any], known: dict[str, type]) -> dict[str, Any]:
        out = {}
        for key, value in data.items():
            if key not in known:
                raise self.fail(table, key, f"unknown key (known: {', '.join(sorted(known))})")
            want = known[key]
            if want is float and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if not isinstance(value, want) or (want is int and isinstance(value, bool)):
                raise self.fail(table, key, f"must be {_KIND[want]}, not {value!r}")
            if isinstance(value, list) and not all(isinstance(v, str) for v in value):
                raise self.fail(table, key, "must be a list of strings")
            if key in _CHOICES and value not in _CHOICES[key]:
                raise self.fail(table, key, f"must be one of {', '.join(_CHOICES[key])}, not {value!r}")
            out[key] = value
        return out

    def files(self, table: str, key: str, patterns: list[str], folders: bool) -> list[Path]:
        base = self.path.parent
        found: list[Path] = []
        for pattern in patterns:
            full = str(base / pattern)
            hits = sorted(Path(p) for p in glob.glob(full)) if glob.has_magic(pattern) else [Path(full)]
            hits = [p for p in hits if (p.is_dir() if folders else p.is_file())]
            if not hits:
                what = "folder" if folders else "file"
                raise self.fail(table, key, f"{pattern!r} names no {what}"
                                + (" (no match)" if glob.has_magic(pattern) else ""))
            found += [p for p in hits if p not in found]
        return found


_KIND = {list: "a list", str: "a string", float: "a number", int: "a whole number", bool: "true or false",
         dict: "a table"}


def read_study(path: str | Path) -> Study:
    """Read and check a study file; every path resolved, every recording named."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("study file not found", path)
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FormatError(f"not valid TOML: {exc}", path) from None
    r = _Reader(path.resolve(), text)
    top = r.typed("", data, _TOP)
    tracker = _tracker(r, top.get("tracker", {}))
    exports = top.get("exports", [])
    for fmt in exports:
        if fmt not in EXPORTS:
            raise r.fail("", "exports", f"{fmt!r} is not one of {', '.join(EXPORTS)}")
    if top.get("task_frames", 300) < 1:
        raise r.fail("", "task_frames", "must be 1 or more")
    plans = _plans(r, top)
    kept = [p for p in plans if p is not None]
    if not kept:
        raise r.fail("", "recordings", "the study names no recording")
    return Study(r.path, tuple(kept), tracker, tuple(exports), top.get("report", True),
                 top.get("task_frames", 300))


def _plans(r: _Reader, top: dict[str, Any]) -> list[RecordingPlan | None]:
    """The plan of every recording: those listed under ``recordings`` (named after their
    folders), then those given as ``[recording.NAME]`` tables of their own (by a gaze
    table and video); None where a recording is skipped."""
    tables = top.get("recording", {})
    listed = r.files("", "recordings", top.get("recordings", []), folders=True)
    names = _names(listed)
    plans = []
    for folder, name in zip(listed, names, strict=True):
        own = tables.get(name, {})
        if not isinstance(own, dict):
            raise r.fail("recording", name, "must be a table")
        plans.append(_plan(r, name, {"path": str(folder)}, top, r.typed(f"recording.{name}", own,
                                                                         _OVERRIDES)))
    for name, own in tables.items():
        if name in names:
            continue
        if not isinstance(own, dict):
            raise r.fail("recording", name, "must be a table")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
            raise r.fail("recording", name, "a recording's name is its output folder's: letters, "
                         "digits, '.', '_' and '-'")
        plans.append(_plan(r, name, _route(r, name, own), top,
                           r.typed(f"recording.{name}", {k: v for k, v in own.items()
                                                         if k not in _GENERIC}, _OVERRIDES)))
    return plans


def _tracker(r: _Reader, data: dict[str, Any]) -> dict[str, Any]:
    known = {f.name for f in fields(TrackerConfig)}
    for key in data:
        if key not in known:
            raise r.fail("tracker", key, "is not a tracker setting")
    try:
        TrackerConfig(**data)
    except (TypeError, ValueError, ConfigError) as exc:
        raise r.fail("tracker", next(iter(data), ""), str(getattr(exc, "problem", exc))) from None
    return dict(data)


def _names(folders: list[Path]) -> list[str]:
    """Each folder's name, with as many parent folders as make the names differ."""
    depth = 1
    while True:
        names = ["_".join(f.parts[-depth:]) for f in folders]
        if len(set(names)) == len(names) or depth > 8:
            return names
        depth += 1


def _route(r: _Reader, name: str, own: dict[str, Any]) -> dict[str, Any]:
    table = f"recording.{name}"
    if "path" in own:
        return {"path": str(r.files(table, "path", [str(own["path"])], folders=True)[0])}
    generic = r.typed(table, {k: v for k, v in own.items() if k in _GENERIC}, _GENERIC)
    if "gaze" not in generic or "video" not in generic:
        raise r.fail("recording", name, "names no recording the globs list: give path, or gaze and video")
    from ..readers.generic import GenericOptions, parse_columns

    for key in ("gaze", "video", "camera"):
        if key in generic:
            generic[key] = str(r.files(table, key, [generic[key]], folders=False)[0])
    try:
        if "columns" in generic:
            generic["columns"] = parse_columns(generic["columns"])
        opt = GenericOptions(**generic)
    except ConfigError as exc:
        named = [k for k in ("columns", "time_unit", "coords", "origin") if k in generic]
        raise r.fail(table, named[0] if named else "gaze", exc.problem) from None
    from dataclasses import asdict

    return {"generic": asdict(opt)}


def _plan(r: _Reader, name: str, route: dict[str, Any], top: dict[str, Any],
          own: dict[str, Any]) -> RecordingPlan | None:
    if own.get("skip", False):
        return None
    method, keyframe = own.get("method", top.get("method", "anchor")), own.get("keyframe")
    if method == "chain" and keyframe is None:
        raise r.fail(f"recording.{name}" if "method" in own else "", "method",
                     f"the chain method maps onto a keyframe: give recording.{name}.keyframe")
    if keyframe is not None and keyframe < 0:
        raise r.fail(f"recording.{name}", "keyframe", "must be a frame number, 0 or more")
    table = f"recording.{name}" if "references" in own else ""
    refs = [] if keyframe is not None else r.files(
        table, "references", own.get("references", top.get("references", [])), folders=False)
    if not refs and keyframe is None:
        raise r.fail(table, "references", f"no reference image given (nor a keyframe for {name})")
    aois = own.get("aois", top.get("aois", ""))
    if aois:
        aois = str(r.files(f"recording.{name}" if "aois" in own else "", "aois", [aois], folders=False)[0])
    fmt = own.get("format", top.get("format", ""))
    if "path" in route and fmt:
        route = {**route, "format": fmt}
    start, end = own.get("start"), own.get("end")
    if start is not None and end is not None and end <= start:
        raise r.fail(f"recording.{name}", "end", f"must be after start ({start})")
    return RecordingPlan(name, route, tuple(str(p) for p in refs), aois,
                         own.get("occlusion", top.get("occlusion", "auto")),
                         own.get("fixations", top.get("fixations", "ivt")), start, end, keyframe, method)
