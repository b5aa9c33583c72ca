"""The ``gazemap`` command line's arguments: every command's options, declared once."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import __version__

__all__ = ["parser"]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, not {text!r}") from None
    return w, h


def _generic_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("a gaze CSV beside a video, instead of a recording folder")
    g.add_argument("--gaze", type=Path, help="gaze table (comma-, tab- or semicolon-separated)")
    g.add_argument("--video", type=Path, help="scene video")
    g.add_argument("--camera", type=Path, help="camera.json (default: no distortion)")
    g.add_argument("--columns", default="time=timestamp,x=x,y=y",
                   help="time=COL,x=COL,y=COL[,confidence=COL][,frame=COL] (default "
                   "time=timestamp,x=x,y=y); frame: the video frame number of each sample, which "
                   "puts the gaze on the video clock (time may then be left out)")
    g.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), default="s")
    g.add_argument("--coords", choices=("px", "normalized"), default="px")
    g.add_argument("--origin", choices=("top", "bottom"), default="top")
    g.add_argument("--offset", type=float, default=0.0,
                   help="seconds added to gaze times to put them on the video clock")


def parser() -> argparse.ArgumentParser:
    """The parser of every command (``gazemap --help`` lists them)."""
    p = argparse.ArgumentParser(prog="gazemap", description="Map gaze from the scene video of a "
                                "head-mounted eye tracker onto reference images and their AOIs.")
    p.add_argument("--version", action="version", version=f"gazemap {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="summarize a recording and list its problems")
    info.add_argument("recording", type=Path, nargs="?")
    info.add_argument("--format", help="force a reader instead of detecting the format")
    _generic_options(info)

    mp = sub.add_parser("map", help="map gaze onto reference images or a keyframe")
    mp.add_argument("recording", type=Path, nargs="?")
    _generic_options(mp)
    src = mp.add_mutually_exclusive_group(required=True)
    src.add_argument("--reference", type=Path, action="append",
                     help="a reference image (repeat for several)")
    src.add_argument("--keyframe", type=int, help="use the undistorted frame N as reference")
    mp.add_argument("--aois", type=Path, help="AOIs file (reference pixels; raw frame pixels "
                    "of the keyframe with --keyframe)")
    mp.add_argument("--out", type=Path, required=True, help="output folder: new, empty or an "
                    "earlier gazemap output (only what mapping writes is replaced)")
    mp.add_argument("--force", action="store_true", help="write into a folder that holds other "
                    "files (they are kept; none is deleted)")
    mp.add_argument("--start", type=float, help="section start (s from the first frame)")
    mp.add_argument("--end", type=float, help="section end (s from the first frame)")
    mp.add_argument("--frames", action="store_true", help="--start/--end are frame numbers")
    mp.add_argument("--format", help="force a reader instead of detecting the format")
    mp.add_argument("--cache-dir", type=Path, help="cache folder (default ~/.cache/gazemap)")
    mp.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    mp.add_argument("--workers", type=_count, default=0,
                    help="chunks computed at once (default: one per CPU core, at most 4)")
    mp.add_argument("--occlusion", choices=("auto", "off"), default="auto",
                    help="auto: a gaze point whose surroundings do not match the reference is "
                    "reported occluded (default); off: never (the reference shows changing "
                    "content, a screen); per AOI: \"dynamic\": true in the AOIs file")
    mp.add_argument("--method", choices=("anchor", "chain"), default="anchor",
                    help="anchor: registration against the reference (default); chain: the "
                    "thesis's consecutive-frame chain to a keyframe (needs --keyframe)")

    pc = sub.add_parser("precompute", help="fill the chain method's matrix cache for a whole video")
    pc.add_argument("recording", type=Path, nargs="?")
    pc.add_argument("--format", help="force a reader instead of detecting the format")
    pc.add_argument("--cache-dir", type=Path, help="cache folder (default ~/.cache/gazemap)")
    _generic_options(pc)

    an = sub.add_parser("analyze", help="fixations, AOI metrics, heatmaps and scanpaths of a mapping")
    an.add_argument("out", type=Path, help="a mapping output folder")
    an.add_argument("--fixations", choices=("ivt", "idt"), default="ivt",
                    help="fixation detector (default ivt)")
    an.add_argument("--sigma", type=float, help="heatmap kernel in reference pixels "
                    "(default 2%% of the reference width)")

    ex = sub.add_parser("export", help="write a mapping for other tools")
    ex.add_argument("out", type=Path, help="a mapping output folder")
    ex.add_argument("--format", dest="fmt", choices=("eyetrace", "csv", "parquet"), default="eyetrace")
    ex.add_argument("--to", type=Path, help="folder to write (default OUT/export/FORMAT)")

    vi = sub.add_parser("video", help="scene video with gaze and references; reference views")
    vi.add_argument("out", type=Path, help="a mapping output folder")
    vi.add_argument("--recording", type=Path, help="the recording (default: the one mapped)")
    vi.add_argument("--format", help="force a reader for --recording")
    vi.add_argument("--kind", choices=("scene", "reference", "chain", "all"), default="all",
                    help="chain: the thesis's tracking visualization (--method chain mappings); "
                    "all: every kind that applies")

    hm = sub.add_parser("heatmap", help="one heatmap of a reference over several mappings")
    hm.add_argument("outs", type=Path, nargs="+", help="mapping output folders")
    hm.add_argument("--reference", required=True, help="reference name")
    hm.add_argument("--out", type=Path, required=True, help="PNG to write")
    hm.add_argument("--by", choices=("samples", "fixations"), default="samples")
    hm.add_argument("--sigma", type=float, help="kernel in reference pixels")

    ev = sub.add_parser("evaluate", help="AOI hits against manual annotations (thesis table)")
    ev.add_argument("out", type=Path, help="a mapping output folder")
    ev.add_argument("--annotations", type=Path, required=True, help="CSV aoi,start,end")
    ev.add_argument("--frames", action="store_true", help="start/end are frame numbers")
    ev.add_argument("--unit", choices=("frame", "sample"), default="frame")
    ev.add_argument("--json", action="store_true", help="print JSON instead of a table")

    rp = sub.add_parser("report", help="one self-contained HTML report of a mapping")
    rp.add_argument("out", type=Path, help="a mapping output folder")
    rp.add_argument("--to", type=Path, help="HTML file (default OUT/report.html)")

    ca = sub.add_parser("calibrate", help="camera intrinsics from a chessboard video")
    ca.add_argument("video", type=Path)
    ca.add_argument("--board", type=_size, default=(9, 6), help="inner corners, e.g. 9x6 (default)")
    ca.add_argument("--square", type=float, default=25.0, help="square side in mm (default 25)")
    ca.add_argument("--fisheye", action="store_true", help="fit the fisheye (Kannala-Brandt) model")
    ca.add_argument("--max-views", type=int, default=40)
    ca.add_argument("--out", type=Path, help="camera.json to write (default: beside the video)")

    ba = sub.add_parser("batch", help="map a whole study (a TOML file) in parallel, resumable",
                        description="Map every recording of a study file onto its references, "
                        "analyze it, and write the study's tables, heatmaps and report.  Work runs on "
                        "Dask: a local cluster of processes, or an existing scheduler.  Finished tasks "
                        "are not run again; a changed input reruns only what it touches.")
    ba.add_argument("study", type=Path, help="study file (TOML; see docs/batch.md)")
    ba.add_argument("--out", type=Path, required=True, help="output folder: new, empty or an "
                    "earlier output of this command")
    ba.add_argument("--workers", type=_count, default=0,
                    help="local worker processes (default: one per core, at most 8)")
    ba.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786): run "
                    "there instead; every worker must see the study's files at the same paths")
    ba.add_argument("--dry-run", action="store_true", help="print what would run and why, run nothing")
    ba.add_argument("--force", action="store_true", help="write into a folder that holds other "
                    "files (they are kept; none is deleted)")

    ui = sub.add_parser("ui", help="the workbench: a local web app for the whole workflow",
                        description="Start the workbench on 127.0.0.1 and open it in the browser. "
                        "It reads and writes only inside the folders given (the first holds the "
                        "project file); the address it prints carries the token every request needs.")
    ui.add_argument("folders", type=Path, nargs="*", help="folders it may use (default: this folder)")
    ui.add_argument("--port", type=_count, default=0, help="port (default: a free one)")
    ui.add_argument("--no-browser", action="store_true", help="print the address only")

    syn = sub.add_parser("synth", help="render a synthetic recording with exact truth")
    syn.add_argument("out", type=Path, nargs="?")
    syn.add_argument("--scene", default="calm", help="scene name (see --list); default calm")
    syn.add_argument("--list", action="store_true", help="list the scenes and exit")
    syn.add_argument("--seconds", type=float, help="duration (default: the scene's own)")
    syn.add_argument("--size", type=_size, help="WxH, default the lens's own (1280x720 for fisheye "
                     "and pinhole, 1600x1200 neon, 1088x1080 invisible)")
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--lens", choices=("fisheye", "pinhole", "neon", "invisible"), default="fisheye",
                     help="fisheye: the thesis's calibration (default); pinhole: radial-tangential; "
                     "neon: the shared Neon recording's scene camera; invisible: an Invisible-like one")
    syn.add_argument("--gaze-rate", type=float, default=120.0, help="Hz, default 120")
    syn.add_argument("--force", action="store_true", help="write into a folder that holds other "
                     "files (they are kept; none is deleted)")
    return p


def _count(text: str) -> int:
    """argparse type: a whole number >= 0."""
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return int(text)
