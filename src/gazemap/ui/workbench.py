"""What the workbench's endpoints do, over the library: a project, the folders it may
touch, the recordings it has open, and the mapping jobs.  The web layer
(:mod:`~gazemap.ui.server`) only turns requests into these calls and their answers
into JSON, images and files.
"""

from __future__ import annotations

import io
import math
import threading
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import ConfigError, FormatError
from ..recording import Recording, clock_shift, describe
from .frames import FrameSource
from .jobs import Job, Jobs, output_summary, progress_of
from .project import Project, safe_name
from .sandbox import Sandbox

__all__ = ["Workbench", "MAX_UPLOAD"]

MAX_UPLOAD = 40 * 2**20
"""Largest reference image accepted by upload (bytes)."""


class Workbench:
    """What the web app does, as a library: the project's recordings, references, AOIs, runs
    and results, inside the folders it was given; every endpoint of the server calls one of
    these."""
    def __init__(self, folders: list[Path]):
        self.sandbox = Sandbox(folders)
        self.project = Project(self.sandbox.roots[0])
        self.jobs = Jobs()
        self._open: dict[str, tuple[Recording, FrameSource]] = {}
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ recordings
    def recording(self, rid: str) -> Recording:
        """Recording ``rid``, opened once and kept."""
        return self._source(rid)[0]

    def frames(self, rid: str) -> FrameSource:
        """The frame source of recording ``rid`` (exact frames and their JPEGs)."""
        return self._source(rid)[1]

    def _source(self, rid: str) -> tuple[Recording, FrameSource]:
        with self._lock:
            if rid not in self._open:
                from ..readers import open_recording

                entry = self.project.recording(rid)
                if entry.get("generic"):
                    rec = self._read_table(entry["generic"])
                else:
                    rec = open_recording(self.sandbox.resolve(entry["path"]), entry.get("format"))
                self._open[rid] = (rec, FrameSource(rec, scrub_folder=self.project.folder))
            return self._open[rid]

    def close(self) -> None:
        """Close every open recording's frames (and stop making scrubbing copies)."""
        with self._lock:
            sources, self._open = list(self._open.values()), {}
        for _, frames in sources:
            frames.close()

    def add(self, body: dict[str, Any]) -> dict[str, Any]:
        """Add what ``body`` names: a gaze table beside a video where it gives ``gaze`` or
        ``video`` (:meth:`add_table`), else the recording folder ``path`` (``format``:
        its reader, None to find it out)."""
        if body.get("gaze") or body.get("video"):
            return self.add_table(body)
        return self.add_recording(str(body.get("path", "")), body.get("format") or None)

    def add_recording(self, path: str, fmt: str | None = None) -> dict[str, Any]:
        """Add the recording at ``path`` (inside the opened folders) after reading it once, so
        that an unreadable one is refused with its reason."""
        from ..readers import open_recording

        folder = self.sandbox.resolve(path)
        open_recording(folder, fmt)  # refused here, with its reason, if unreadable
        return self.project.add_recording(folder, fmt)

    def add_table(self, spec: dict[str, Any]) -> dict[str, Any]:
        """Add a gaze table beside a scene video (the command line's ``--gaze ... --video
        ...``): ``spec`` names ``gaze``, ``video`` and, where there is one, ``camera`` (paths
        inside the opened folders), and says how to read the table: ``columns``
        (``time=COL,x=COL,y=COL[,confidence=COL][,frame=COL]``), ``time_unit``, ``coords``,
        ``origin`` and ``offset`` (s added to its clock).  Read once, so that an
        unreadable one is refused with its reason; a clock that does not meet the video's
        is not refused: the page is where it is lined up (:meth:`settings`)."""
        from ..readers.generic import GenericOptions, parse_columns

        if not spec.get("gaze") or not spec.get("video"):
            raise ConfigError("a gaze table needs its gaze file and its scene video")
        given: dict[str, Any] = {k: str(spec[k]) for k in ("camera", "time_unit", "coords", "origin")
                                 if spec.get(k)}  # the rest as GenericOptions has them
        if columns := spec.get("columns"):
            given["columns"] = parse_columns(columns) if isinstance(columns, str) else dict(columns)
        opt = GenericOptions(str(spec["gaze"]), str(spec["video"]), offset=_seconds(spec.get("offset", 0.0)),
                             **given)
        generic = self._inside(asdict(opt))
        self._read_table(generic)  # refused here, with its reason, if unreadable
        return self.project.add_recording(Path(generic["gaze"]), "generic", generic)

    def _inside(self, generic: dict[str, Any]) -> dict[str, Any]:
        """Gaze table options ``generic`` with their files looked up inside the opened
        folders (absolute paths)."""
        paths = {k: str(self.sandbox.resolve(str(generic[k]))) for k in ("gaze", "video", "camera")
                 if generic.get(k)}
        return {**generic, **paths}

    def _read_table(self, generic: dict[str, Any]) -> Recording:
        """The gaze table and video that ``generic`` describes (:meth:`_inside` the opened
        folders)."""
        from ..readers.generic import GenericOptions, read_generic_options

        return read_generic_options(GenericOptions(**self._inside(generic)))

    def settings(self, rid: str, body: dict[str, Any]) -> dict[str, Any]:
        """Set what ``body`` gives of recording ``rid``'s settings: ``occlusion`` (auto or
        off) and, for a gaze table, ``offset`` (s added to its clock; the table is read
        again with it, so that the gaze on the frames and the clock's check follow at
        once).  A mapping made before keeps the offset it was made with (``run.json``)."""
        entry, fields = self.project.recording(rid), {}
        if "occlusion" in body:
            if body["occlusion"] not in ("auto", "off"):
                raise ConfigError("occlusion is auto or off")
            fields["occlusion"] = body["occlusion"]
        if "offset" in body:
            if not entry.get("generic"):
                raise ConfigError("the clock offset is for a gaze table beside a video: a recording "
                                  "folder's reader puts its gaze on the video's clock itself")
            if not _own_clock(entry["generic"]):
                raise ConfigError("this gaze table is put on the video's clock by its frame index "
                                  "(columns frame=...): an offset does not apply")
            generic = {**entry["generic"], "offset": _seconds(body["offset"])}
            rec = self._read_table(generic)
            frames = self.frames(rid)
            with self._lock:
                self._open[rid] = (rec, frames)
            fields["generic"] = generic
        return self.project.update(rid, **fields)

    def info(self, rid: str) -> dict[str, Any]:
        """What the page shows of recording ``rid``: the summary of ``gazemap info`` with its
        problems, its size, frame rate and frame times (s from the first frame), the
        scrubbing copy's state and, for a gaze table on a clock of its own, its clock offset
        and the one that would line up the clocks where they do not meet (None where they
        do; both None for a recording folder or a table aligned by its frame index)."""
        rec = self.recording(rid)
        summary, problems = describe(rec)
        t0 = float(rec.frame_times[0])
        own = _own_clock(rec.metadata.get("generic") if rec.metadata.get("format") == "generic" else None)
        offset = float(rec.metadata.get("clock_offset_s", 0.0)) if own else None
        shift = clock_shift(rec) if offset is not None else None
        return {"summary": _plain(summary), "problems": [p.message for p in problems],
                "offset": offset,
                "suggested_offset": None if offset is None or shift is None else round(offset + shift, 6),
                "frame_count": rec.frame_count, "frame_rate": rec.frame_rate,
                "width": rec.camera.width, "height": rec.camera.height, "first_frame_time": t0,
                "frame_times": [round(float(t) - t0, 6) for t in rec.frame_times],
                "scrubbing_copy": self.frames(rid).scrub_status()}

    def gaze(self, rid: str, first: int, stop: int) -> list[dict[str, Any]]:
        """The gaze samples nearest to frames ``first .. stop - 1``, raw scene pixels."""
        from ..video import nearest

        rec = self.recording(rid)
        g = rec.gaze
        near = nearest(rec.frame_times, g.timestamps, tolerance=rec.frame_interval)
        idx = np.flatnonzero((near >= first) & (near < stop))
        return [{"frame": int(near[i]), "x": float(g.xy[i, 0]), "y": float(g.xy[i, 1]),
                 "confidence": float(g.confidence[i])} for i in idx if np.isfinite(g.xy[i]).all()]

    # ------------------------------------------------------------------ references
    def add_photo(self, rid: str, path: str | None = None, upload: bytes | None = None,
                  filename: str = "") -> dict[str, Any]:
        """A reference photo by a path inside the folders opened, or uploaded (kept in
        the project folder's ``references``)."""
        if upload is not None:
            if len(upload) > MAX_UPLOAD:
                raise ConfigError(f"the image is larger than {MAX_UPLOAD // 2**20} MiB")
            image = cv2.imdecode(np.frombuffer(upload, np.uint8), cv2.IMREAD_COLOR)
            if image is None or min(image.shape[:2]) < 16:
                raise FormatError(f"{filename or 'the upload'} is not a readable image")
            name = safe_name(Path(filename).stem) or "reference"
            dest = self.project.folder / "references" / f"{name}.png"
            from ..ownership import owned_file

            with owned_file(dest, "ui", ".part.png") as tmp:
                cv2.imwrite(str(tmp), image)
            source = dest
        else:
            from ..references import load_reference

            source = self.sandbox.resolve(path or "")
            load_reference(source)  # refused here if not an image
            name = safe_name(source.stem)
        return self.project.add_reference(rid, {"name": name, "kind": "photo", "path": str(source)})

    def add_keyframe(self, rid: str, frame: int) -> dict[str, Any]:
        """Take frame ``frame`` of recording ``rid`` as its keyframe (the frame undistorted)."""
        rec = self.recording(rid)
        if not 0 <= frame < rec.frame_count:
            raise ConfigError(f"frame {frame} is outside the video (0..{rec.frame_count - 1})")
        return self.project.add_reference(rid, {"name": f"keyframe_{frame}", "kind": "keyframe",
                                                "frame": int(frame)})

    def reference_png(self, rid: str, name: str) -> bytes:
        """The image of reference ``name`` of recording ``rid`` as PNG: the photo, or the
        keyframe undistorted."""
        entry = self._reference_entry(rid, name)
        if entry["kind"] == "keyframe":
            image = self.frames(rid).image(entry["frame"], undistorted=True)
        else:
            read = cv2.imread(str(self.sandbox.resolve(entry["path"])), cv2.IMREAD_COLOR)
            if read is None:
                raise FormatError("reference image missing or unreadable", entry["path"])
            image = read
        return cv2.imencode(".png", image)[1].tobytes()

    def _reference_entry(self, rid: str, name: str) -> dict[str, Any]:
        for entry in self.project.recording(rid)["references"]:
            if entry["name"] == name:
                return entry
        raise KeyError(name)

    def set_aois(self, rid: str, reference: str, aois: list[dict[str, Any]]) -> None:
        """Set the AOIs of ``reference`` of recording ``rid``, each a name and four corners,
        names distinct."""
        checked = []
        for a in aois:
            corners = np.asarray(a.get("corners", []), np.float64)
            name = str(a.get("name", "")).strip()
            if not name or corners.shape != (4, 2) or not np.isfinite(corners).all():
                raise ConfigError("an AOI needs a name and four [x, y] corners")
            checked.append({"name": name, "corners": corners.tolist()})
        if len({a["name"] for a in checked}) != len(checked):
            raise ConfigError("AOI names must differ")
        self.project.set_aois(rid, reference, checked)

    def copy_aois(self, rid: str, reference: str, to: list[str]) -> list[str]:
        """Copy one reference's AOIs to the same-named reference of other recordings."""
        aois = self.project.recording(rid)["aois"].get(reference, [])
        copied = []
        for other in to:
            if any(r["name"] == reference for r in self.project.recording(other)["references"]):
                self.project.set_aois(other, reference, aois)
                copied.append(other)
        return copied

    # ------------------------------------------------------------------ mapping
    def run(self, rid: str) -> Job:
        """Start mapping recording ``rid`` in the background; the job reports its progress."""
        entry = self.project.recording(rid)
        if not entry["references"]:
            raise ConfigError("add a reference photo or take a keyframe first")
        self.recording(rid)  # opened now: a reading error is said at once
        return self.jobs.start(rid, lambda job: self._map(rid, job))

    def _map(self, rid: str, job: Job) -> str:
        from ..analysis import analyze, write_analysis
        from ..mapping import AOI, MapConfig, map_keyframe, map_recording, write_result
        from ..mapping.aoi import whole_image_aoi
        from ..mapping.cache import default_cache_dir
        from ..references import load_reference
        from ..viz import write_heatmaps, write_report

        entry, rec = self.project.recording(rid), self.recording(rid)
        config = MapConfig(occlusion_check=entry.get("occlusion", "auto"))
        kw = {"config": config, "cache_dir": default_cache_dir(), "progress": progress_of(job),
              "cancel": job.cancel.is_set}
        refs = entry["references"]
        if refs[0]["kind"] == "keyframe":
            name = refs[0]["name"]
            rois = [{**a, "space": "reference"} for a in entry["aois"].get(name, [])] or None
            result = map_keyframe(rec, refs[0]["frame"], rois, **kw)
        else:
            loaded = [load_reference(self.sandbox.resolve(r["path"]), r["name"]) for r in refs]
            aois = [AOI(a["name"], r.name, np.asarray(a["corners"], np.float64))
                    for r in loaded for a in entry["aois"].get(r.name, [])]
            aois += [whole_image_aoi(r.name, *r.size) for r in loaded if not entry["aois"].get(r.name)]
            result = map_recording(rec, loaded, aois, **kw)
        out = self.project.output(rid)
        inputs = [rec.video_path] + [Path(p) for p in (rec.metadata.get("gaze_path"),) if p]
        write_result(result, out, protect=inputs)
        from ..mapping import read_result

        mapped = read_result(out)  # with the corrections made by hand
        analysis = analyze(mapped)
        write_analysis(analysis, out, mapped.run.get("first_frame_time"))
        write_heatmaps(mapped, analysis, out)
        write_report(mapped, analysis, out / "report.html")
        return output_summary(out, result.run)

    # ------------------------------------------------------------------ exports
    def export_zip(self, rid: str, fmt: str) -> bytes:
        """Every table of the mapping (and its analysis) in ``fmt``, as a zip file."""
        import tempfile

        from ..export import TABLE_FORMATS, eyetrace_tables, result_tables
        from ..export.eyetrace import write_journal
        from .results import analysis_of

        result, analysis = analysis_of(self.project.output(rid))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf, tempfile.TemporaryDirectory() as tmp:
            if fmt == "eyetrace":
                for name, df in eyetrace_tables(result).items():
                    write_journal(df, Path(tmp) / "t.tsv")
                    zf.write(Path(tmp) / "t.tsv", safe_name(name))
            elif fmt in TABLE_FORMATS:
                extra = {"fixations": analysis.fixations, "aoi_metrics": analysis.aoi_metrics}
                for name, df in result_tables(result, extra).items():
                    data = df.to_csv(index=False).encode() if fmt == "csv" else _parquet(df)
                    zf.writestr(f"{name}.{fmt}", data)
            else:
                raise ConfigError(f"unknown export format {fmt!r} (csv, parquet, eyetrace)")
        return buf.getvalue()


def _parquet(df: Any) -> bytes:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return buf.getvalue()


def _own_clock(generic: dict[str, Any] | None) -> bool:
    """Whether the gaze table read by options ``generic`` (None: a recording folder) is on
    a clock of its own, which an offset puts on the video's: not where it is aligned by
    its frame index."""
    return isinstance(generic, dict) and "frame" not in generic.get("columns", {})


def _seconds(value: Any) -> float:
    """A clock offset given on the page, in seconds."""
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"the clock offset is a number of seconds, not {value!r}") from None
    if not math.isfinite(seconds):
        raise ConfigError(f"the clock offset is a number of seconds, not {value!r}")
    return seconds


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with NaN as None (JSON has no NaN)."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in values.items()}
