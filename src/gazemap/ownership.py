"""Which files in a folder gazemap wrote, so that no command replaces or deletes a file
it did not write.

Each folder gazemap writes into holds a manifest, ``.gazemap.json``: the relative path
of every file a command wrote there, with the command's name (``map``, ``synth``,
``analyze``, ...).  The rules:

- A file may be replaced by a command where it does not exist yet, where the nearest
  manifest above it lists it as that command's, or where its folder is an output of an
  older gazemap that kept no manifest (recognised by its ``run.json`` or synthetic
  ``meta.json``); nowhere else.
- A whole output (``map``, ``synth``) goes to a new or empty folder or to an earlier
  output of the same command; a folder holding anything else is refused unless
  ``force``, which writes beside those files and still replaces none of them.  Into an
  earlier output only what the command writes is replaced; files its previous run wrote
  and this one does not (a reference no longer mapped) are removed; nothing else is.
- A file that is an input of the job (``protect``) is never replaced, ``force`` or not.

Everything is written under temporary names beside its place and renamed into place,
the manifest last.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

from ._io import atomic_file
from .errors import ConfigError

__all__ = ["MANIFEST", "check_folder", "owned_file", "owned_dir"]

MANIFEST = ".gazemap.json"
_LOCK = threading.Lock()  # manifests are read, changed and rewritten under it

# what outputs of gazemap before manifests held, by the file that marks them
_LEGACY_MAP = ("gaze.csv", "scene_gaze.csv", "aoi_hits.csv", "aois.json", "run.json")
_LEGACY_REF = ("gaze.csv", "homographies.csv", "reference.png", "planes.csv")
_LEGACY_SYNTH = ("scene.mp4", "scene_timestamps.csv", "gaze.csv", "camera.json", "meta.json")


def _read_manifest(folder: Path) -> dict[str, str] | None:
    path = folder / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"]
        return {str(k): str(v) for k, v in files.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise ConfigError("is not a manifest gazemap can read; move it away to write here",
                          path) from None


def _write_manifest(folder: Path, files: dict[str, str]) -> None:
    data = {"written_by": "gazemap", "files": dict(sorted(files.items()))}
    with atomic_file(folder / MANIFEST) as tmp:
        tmp.write_text(json.dumps(data, indent=1) + "\n")


def _legacy(folder: Path) -> dict[str, str] | None:
    """The files an output of an older gazemap (no manifest) holds, or None if the
    folder is not one."""
    run, meta = folder / "run.json", folder / "meta.json"
    try:
        if run.is_file():
            data = json.loads(run.read_text(encoding="utf-8"))
            if isinstance(data, dict) and "gazemap_version" in data:
                refs = [str(r) for r in data.get("references", [])]
                names = list(_LEGACY_MAP) + [f"{r}/{n}" for r in refs for n in _LEGACY_REF]
                return {n: "map" for n in names if (folder / n).is_file()}
        if meta.is_file() and json.loads(meta.read_text(encoding="utf-8")).get("device") == "gazemap synth":
            names = list(_LEGACY_SYNTH) + [str(p.relative_to(folder)) for sub in ("truth", "references")
                                           for p in (folder / sub).glob("*") if p.is_file()]
            return {n: "synth" for n in names if (folder / n).is_file()}
    except (OSError, ValueError, AttributeError):
        return None
    return None


def _owner(path: Path) -> tuple[Path, dict[str, str]] | None:
    """The folder whose manifest governs ``path`` (the nearest above it that has one or
    is an older gazemap output) and what it lists, or None."""
    for folder in Path(path).resolve().parents:
        files = _read_manifest(folder)
        if files is None:
            files = _legacy(folder)
        if files is not None:
            return folder, files
    return None


def _may_replace(path: Path, command: str) -> bool:
    """Whether ``command`` may replace ``path``: it is new, or ``command`` wrote it (its
    manifest says so), or it lies in an older gazemap output (no manifest)."""
    if not path.exists():
        return True
    owner = _owner(path)
    if owner is None:
        return False
    folder, files = owner
    if not (folder / MANIFEST).is_file():
        return True  # an older gazemap output: a file of a name gazemap writes is its own
    return files.get(path.resolve().relative_to(folder).as_posix()) == command


def _check_protected(paths: Iterable[Path], protect: Iterable[Path]) -> None:
    guarded = {Path(p).resolve() for p in protect}
    for p in paths:
        if Path(p).resolve() in guarded:
            raise ConfigError("is an input of this job and would be overwritten: write the "
                              "output elsewhere", p)


def check_folder(out: Path, command: str, force: bool = False, planned: Iterable[str] = (),
                 protect: Iterable[Path] = ()) -> None:
    """Refuse ``out`` as the output folder of ``command`` unless it is new, empty or an
    earlier output of ``command``, or ``force`` is given (see the module's rules); and
    refuse it, ``force`` or not, where one of the ``planned`` files (relative paths)
    would replace an input or a file ``command`` did not write."""
    out = Path(out)
    _check_protected([out / f for f in planned], protect)
    if out.exists() and not out.is_dir():
        raise ConfigError("is a file, not a folder", out)
    if not out.is_dir():
        return
    _check_clashes(out, planned, command)
    owned = _read_manifest(out) or _legacy(out) or {}
    if force or command in owned.values():
        return
    others = sorted(p.name for p in out.iterdir() if p.name != MANIFEST)
    if others:
        shown = ", ".join(others[:4]) + (", ..." if len(others) > 4 else "")
        raise ConfigError(f"holds files gazemap {command} did not write ({shown}): choose a new or "
                          "empty folder, or give --force to write beside them (nothing there is "
                          "deleted or replaced)", out)


def _check_clashes(out: Path, names: Iterable[str], command: str) -> None:
    """Refuse where writing ``names`` (relative paths) into ``out`` would replace a file
    that ``command`` did not write."""
    clash = [f for f in names if (out / f).exists() and not _may_replace(out / f, command)]
    if clash:
        raise ConfigError(f"holds {', '.join(clash[:3])}, which gazemap {command} did not write and "
                          "would replace: write the output elsewhere", out)


def _record(path: Path, command: str) -> None:
    """List ``path`` in the manifest governing it (its folder's, made if none)."""
    with _LOCK:
        owner = _owner(path)
        folder, files = owner if owner is not None else (Path(path).resolve().parent, {})
        if owner is not None and not (folder / MANIFEST).is_file():
            files = dict(files)  # an older output: start its manifest from what it holds
        files[Path(path).resolve().relative_to(folder).as_posix()] = command
        _write_manifest(folder, files)


@contextlib.contextmanager
def owned_file(path: Path, command: str, suffix: str = ".part", force: bool = False,
               protect: Iterable[Path] = ()) -> Iterator[Path]:
    """Like :func:`gazemap._io.atomic_file` for a file whose name gazemap chose: refused
    where it would replace a file gazemap did not write (unless ``force``) or an input;
    listed in the folder's manifest once written."""
    path = Path(path)
    _check_protected([path], protect)
    if not force and not _may_replace(path, command):
        raise ConfigError("exists and was not written by gazemap: move it away or write elsewhere",
                          path)
    with atomic_file(path, suffix) as tmp:
        yield tmp
    _record(path, command)


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


@contextlib.contextmanager
def owned_dir(out: Path, command: str, force: bool = False,
              protect: Iterable[Path] = ()) -> Iterator[Path]:
    """Yield a temporary folder beside ``out``; on success put what was written there
    into ``out``.

    A new or empty ``out`` is the temporary folder renamed.  Into an earlier output
    each file is renamed into its place (``run.json`` and the manifest last), and the
    files that ``command`` wrote there before and did not write now are removed;
    nothing else in ``out`` is touched.  A folder holding other files is refused before
    anything is written, unless ``force``.  On any exception the temporary folder is
    removed and ``out`` is left as it was.
    """
    out = Path(out)
    check_folder(out, command, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    try:
        yield tmp
        written = _files(tmp)
        _check_protected([out / f for f in written], protect)
        if out.is_dir():
            _check_clashes(out, written, command)  # before anything is moved
        if not out.exists() or (out.is_dir() and not any(out.iterdir())):
            if out.exists():
                out.rmdir()
            _write_manifest(tmp, {f: command for f in written})
            os.chmod(tmp, 0o755)
            tmp.rename(out)
            return
        _merge(tmp, out, written, command)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _merge(tmp: Path, out: Path, written: list[str], command: str) -> None:
    """Move ``written`` (relative paths in ``tmp``) into ``out`` and update its manifest."""
    with _LOCK:
        before = _read_manifest(out)
        if before is None:
            before = _legacy(out) or {}
        last = [f for f in written if f in ("run.json", "meta.json")]
        for f in [f for f in written if f not in last] + last:
            dest = out / f
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.is_dir():
                raise ConfigError("is a folder where gazemap writes a file", dest)
            os.replace(tmp / f, dest)
        files = dict(before)
        for f, cmd in before.items():
            if cmd == command and f not in written:
                (out / f).unlink(missing_ok=True)
                del files[f]
                _prune(out, (out / f).parent)
        files.update({f: command for f in written})
        _write_manifest(out, files)


def _prune(out: Path, folder: Path) -> None:
    """Remove ``folder`` and its parents below ``out`` while they are empty."""
    while folder != out and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent
