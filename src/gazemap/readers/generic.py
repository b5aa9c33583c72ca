"""Any gaze table beside any scene video: ``--gaze FILE --video FILE [--camera FILE]
--columns time=...,x=...,y=...[,confidence=...][,frame=...]``.

The table may be comma-, tab- or semicolon-separated (found from its header line, and
named in errors and in ``info``).  Gaze times are in ``time_unit`` (s, ms, us, ns) on
the video's clock (seconds from its first frame) after adding ``offset`` seconds.
Where the table has a frame index per sample (``frame=COL``: the video's frame number,
0 for its first frame, of the frame nearest to the sample, as Pupil's ``world_index``),
the samples are put on the video's clock by it: with a time column, its clock is
shifted by the median of (frame time - sample time) over all samples, so that the
samples keep their own spacing; without one, the samples of a frame are spread evenly
over its interval.  Positions are pixels (origin top-left, OpenCV pixel centres) or
normalized 0..1 from edge to edge, with the origin at the top or the bottom.  Frame
times come from the video.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import DELIMITERS, read_table
from ..camera import load_camera
from ..errors import ConfigError, ConsistencyError, FormatError
from ..recording import Recording
from ..video import probe
from ._common import assemble, pixels_from_normalized, require

__all__ = ["read_generic", "parse_columns", "TIME_UNITS", "GenericOptions", "read_generic_options",
           "generic_from_run"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
COLUMN_KEYS = ("time", "x", "y", "confidence", "frame")


def parse_columns(text: str) -> dict[str, str]:
    """``time=t,x=gx,y=gy[,confidence=c][,frame=f]`` -> {"time": "t", ...}; ``time``
    may be left out where ``frame`` is given."""
    out = {}
    for part in (p for p in text.split(",") if p.strip()):
        key, sep, value = part.partition("=")
        if not sep or key.strip() not in COLUMN_KEYS:
            raise ConfigError(f"--columns entries look like time=COL, x=COL, y=COL[, confidence=COL]"
                              f"[, frame=COL], not {part!r}")
        out[key.strip()] = value.strip()
    missing = [k for k in ("x", "y") if k not in out] + ([] if "time" in out or "frame" in out
                                                         else ["time (or frame)"])
    if missing:
        raise ConfigError(f"--columns is missing {', '.join(missing)}")
    return out


@dataclass(frozen=True)
class GenericOptions:
    """How to read a gaze table (the command line's --gaze route), kept in ``run.json`` so
    that later commands can read the recording again."""

    gaze: str
    video: str
    camera: str | None = None
    columns: dict[str, str] = field(default_factory=lambda: {"time": "timestamp", "x": "x", "y": "y"})
    time_unit: str = "s"
    coords: str = "px"
    origin: str = "top"
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.time_unit not in TIME_UNITS:
            raise ConfigError(f"time unit must be one of {', '.join(TIME_UNITS)}, not {self.time_unit!r}")
        if self.coords not in ("px", "normalized") or self.origin not in ("top", "bottom"):
            raise ConfigError("coordinates are px or normalized, origin top or bottom")


def read_generic(gaze: Path, video: Path, camera: Path | None = None,
                 columns: dict[str, str] | None = None, time_unit: str = "s", coords: str = "px",
                 origin: str = "top", offset: float = 0.0) -> Recording:
    """Read any gaze table with a scene video (``--gaze/--video``): ``columns`` names the time,
    x and y (and confidence, frame) columns; ``time_unit``, ``coords`` (px or normalized)
    and ``origin`` say how to read them; ``offset`` (s) is added to the gaze clock."""
    opt = GenericOptions(str(gaze), str(video), None if camera is None else str(camera),
                         dict(columns or {"time": "timestamp", "x": "x", "y": "y"}), time_unit,
                         coords, origin, float(offset))
    return read_generic_options(opt)


def read_generic_options(opt: GenericOptions) -> Recording:
    """The recording that ``opt`` describes."""
    gaze, video = Path(opt.gaze), require(Path(opt.video), "video")
    cols = opt.columns
    info = probe(video)
    need = [cols[k] for k in ("time", "x", "y", "confidence", "frame") if k in cols]
    df = read_table(require(gaze, "gaze file"), need, sep=None)
    sep = df.attrs["delimiter"]
    ft = info.frame_times - info.frame_times[0]
    t, how = _times(df, cols, opt, ft, gaze)
    x, y = df[cols["x"]].to_numpy(np.float64), df[cols["y"]].to_numpy(np.float64)
    if opt.coords == "normalized":
        xy = pixels_from_normalized(x, y, (info.width, info.height), origin_bottom=opt.origin == "bottom")
    else:
        xy = np.column_stack([x, (info.height - 1) - y if opt.origin == "bottom" else y])
    conf = df[cols["confidence"]].to_numpy(np.float64) if "confidence" in cols else np.ones(len(df))
    if np.any((conf < 0) | (conf > 1)):
        raise FormatError(f"column {cols['confidence']!r} must be within 0..1", gaze)
    cam = load_camera(Path(opt.camera)) if opt.camera is not None else None
    meta = {"format": "generic", "device": "unknown", "root": str(gaze.parent), "clock": how,
            "clock_offset_s": opt.offset, "gaze_table": DELIMITERS.get(sep, repr(sep)),
            "generic": asdict(opt)}
    return assemble(video, ft, t, xy, conf, cam, meta, gaze,
                    None if opt.camera is None else Path(opt.camera))


def _times(df: pd.DataFrame, cols: dict[str, str], opt: GenericOptions, ft: np.ndarray,
           path: Path) -> tuple[np.ndarray, str]:
    """Each sample's time in seconds from the first frame, and how it was found."""
    unit = TIME_UNITS[opt.time_unit]
    own = df[cols["time"]].to_numpy(np.float64) * unit if "time" in cols else None
    if "frame" not in cols:
        assert own is not None
        return own + opt.offset, f"gaze {opt.time_unit} + {opt.offset:g} s on the video clock"
    idx = _frame_index(df[cols["frame"]], len(ft), path, cols["frame"])
    interval = float(np.median(np.diff(ft))) if len(ft) > 1 else 0.0
    if own is None:
        start = np.r_[True, idx[1:] != idx[:-1]]
        run = np.cumsum(start) - 1
        first = np.flatnonzero(start)
        k = np.arange(len(idx)) - first[run]
        n = np.diff(np.r_[first, len(idx)])[run]
        return ft[idx] + ((k + 0.5) / n - 0.5) * interval, "gaze placed on the video clock by its frame index"
    if not np.isfinite(own).all():
        return own, "gaze on the video clock by its frame index"  # NaN rows: assemble names them
    shift = float(np.median(ft[idx] - own))
    return own + shift, (f"gaze {opt.time_unit} put on the video clock by its frame index "
                         f"(shifted {shift:+.6f} s)")


def _frame_index(values: pd.Series, frames: int, path: Path, name: str) -> np.ndarray:
    v = values.to_numpy(np.float64)
    bad = ~np.isfinite(v) | (v != np.round(v))
    if bad.any():
        raise FormatError(f"column {name!r} is not a whole frame number in data row "
                          f"{int(np.argmax(bad)) + 1}", path)
    idx = v.astype(np.int64)
    if idx.min() < 0 or idx.max() >= frames:
        raise ConsistencyError(f"frame index {idx.min()}..{idx.max()} in column {name!r} does not fit "
                               f"the video's {frames} frames (0..{frames - 1})", path)
    if np.any(np.diff(idx) < 0):
        i = int(np.argmax(np.diff(idx) < 0))
        raise FormatError(f"frame index out of order at data row {i + 2}", path)
    return idx


def generic_from_run(data: dict[str, Any]) -> Recording:
    """Read again the recording a ``run.json``'s ``reader`` entry describes."""
    return read_generic_options(GenericOptions(**data))

