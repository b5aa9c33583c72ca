"""Any gaze CSV beside any scene video: ``--gaze FILE --video FILE [--camera FILE]
--columns time=...,x=...,y=...[,confidence=...]``.

Gaze times are in ``time_unit`` (s, ms, ns) on the video's clock (seconds from its
first frame) after adding ``offset`` seconds; positions are pixels (origin top-left,
OpenCV pixel centres) or normalized 0..1 from edge to edge, with the origin at the top
or the bottom.  Frame times come from the video.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import read_table
from ..camera import load_camera
from ..errors import ConfigError, FormatError
from ..recording import Recording
from ..video import probe
from ._common import assemble, pixels_from_normalized, require

__all__ = ["read_generic", "parse_columns", "TIME_UNITS"]

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


def parse_columns(text: str) -> dict[str, str]:
    """``time=t,x=gx,y=gy[,confidence=c]`` -> {"time": "t", ...}."""
    out = {}
    for part in (p for p in text.split(",") if p.strip()):
        key, sep, value = part.partition("=")
        if not sep or key.strip() not in ("time", "x", "y", "confidence"):
            raise ConfigError(f"--columns entries look like time=COL, x=COL, y=COL[, confidence=COL], "
                              f"not {part!r}")
        out[key.strip()] = value.strip()
    missing = [k for k in ("time", "x", "y") if k not in out]
    if missing:
        raise ConfigError(f"--columns is missing {', '.join(missing)}")
    return out


def read_generic(gaze: Path, video: Path, camera: Path | None = None,
                 columns: dict[str, str] | None = None, time_unit: str = "s", coords: str = "px",
                 origin: str = "top", offset: float = 0.0, sep: str = ",") -> Recording:
    cols = columns or {"time": "timestamp", "x": "x", "y": "y"}
    if time_unit not in TIME_UNITS:
        raise ConfigError(f"time unit must be one of {', '.join(TIME_UNITS)}, not {time_unit!r}")
    if coords not in ("px", "normalized") or origin not in ("top", "bottom"):
        raise ConfigError("coordinates are px or normalized, origin top or bottom")
    require(Path(video), "video")
    info = probe(video)
    need = [cols["time"], cols["x"], cols["y"]] + ([cols["confidence"]] if "confidence" in cols else [])
    df = read_table(Path(gaze), need, sep=sep)
    t = df[cols["time"]].to_numpy(np.float64) * TIME_UNITS[time_unit] + offset
    x, y = df[cols["x"]].to_numpy(np.float64), df[cols["y"]].to_numpy(np.float64)
    if coords == "normalized":
        xy = pixels_from_normalized(x, y, (info.width, info.height), origin_bottom=origin == "bottom")
    else:
        xy = np.column_stack([x, (info.height - 1) - y if origin == "bottom" else y])
    conf = df[cols["confidence"]].to_numpy(np.float64) if "confidence" in cols else np.ones(len(df))
    if np.any((conf < 0) | (conf > 1)):
        raise FormatError(f"column {cols['confidence']!r} must be within 0..1", Path(gaze))
    cam = load_camera(camera) if camera is not None else None
    t0 = info.frame_times[0]
    meta = {"format": "generic", "device": "unknown", "root": str(Path(gaze).parent),
            "clock": f"gaze {time_unit} + {offset:g} s on the video clock", "clock_offset_s": offset}
    return assemble(Path(video), info.frame_times - t0, t - t0, xy, conf, cam, meta, Path(gaze), camera)
