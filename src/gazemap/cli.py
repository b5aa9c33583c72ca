"""The ``gazemap`` command line: argument parsing and printing only."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import __version__
from .errors import CancelledError, GazemapError

__all__ = ["main"]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, not {text!r}") from None
    return w, h


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazemap", description=__doc__)
    p.add_argument("--version", action="version", version=f"gazemap {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="summarize a recording and list its problems")
    info.add_argument("recording", type=Path)
    info.add_argument("--format", help="force a reader instead of detecting the format")

    mp = sub.add_parser("map", help="map gaze onto reference images or a keyframe")
    mp.add_argument("recording", type=Path)
    src = mp.add_mutually_exclusive_group(required=True)
    src.add_argument("--reference", type=Path, action="append",
                     help="a reference image (repeat for several)")
    src.add_argument("--keyframe", type=int, help="use the undistorted frame N as reference")
    mp.add_argument("--aois", type=Path, help="AOIs file (reference pixels; raw frame pixels "
                    "of the keyframe with --keyframe)")
    mp.add_argument("--out", type=Path, required=True, help="output folder")
    mp.add_argument("--start", type=float, help="section start (s from the first frame)")
    mp.add_argument("--end", type=float, help="section end (s from the first frame)")
    mp.add_argument("--frames", action="store_true", help="--start/--end are frame numbers")
    mp.add_argument("--format", help="force a reader instead of detecting the format")
    mp.add_argument("--cache-dir", type=Path, help="cache folder (default ~/.cache/gazemap)")
    mp.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")

    syn = sub.add_parser("synth", help="render a synthetic recording with exact truth")
    syn.add_argument("out", type=Path, nargs="?")
    syn.add_argument("--scene", default="calm", help="scene name (see --list); default calm")
    syn.add_argument("--list", action="store_true", help="list the scenes and exit")
    syn.add_argument("--seconds", type=float, help="duration (default: the scene's own)")
    syn.add_argument("--size", type=_size, default=(1280, 720), help="WxH, default 1280x720")
    syn.add_argument("--seed", type=int, default=0)
    syn.add_argument("--gaze-rate", type=float, default=120.0, help="Hz, default 120")
    return p


def _cmd_info(args: argparse.Namespace) -> int:
    from .readers import open_recording
    from .recording import describe

    rec = open_recording(args.recording, args.format)
    summary, problems = describe(rec)
    labels = {
        "video": "video", "size": "size", "duration_s": "duration", "frames": "frames",
        "frame_rate_hz": "frame rate", "gaze_samples": "gaze samples", "gaze_rate_hz": "gaze rate",
        "low_confidence_share": "low confidence", "camera_model": "camera model",
        "device": "device", "format": "format",
    }
    units = {"duration_s": " s", "frame_rate_hz": " Hz", "gaze_rate_hz": " Hz"}
    for key, label in labels.items():
        value = summary[key]
        if key == "low_confidence_share":
            text = f"{value:.1%} of samples below confidence 0.6"
        elif isinstance(value, float):
            text = f"{value:.3f}{units.get(key, '')}"
        else:
            text = f"{value}{units.get(key, '')}"
        print(f"{label:>15}: {text}")
    if problems:
        print(f"{'problems':>15}:")
        for prob in problems:
            print(f"{'':>15}  - {prob.message}")
    else:
        print(f"{'problems':>15}: none found")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from .synth import SynthOptions, scene_names, synthesize
    from .synth.scenes import __doc__ as scenes_doc

    if args.list:
        print("\n".join(scene_names()))
        print(scenes_doc)
        return 0
    if args.out is None:
        raise GazemapError("an output folder is required (or --list)")
    from .progress import ProgressBar

    opt = SynthOptions(scene=args.scene, seconds=args.seconds, width=args.size[0],
                       height=args.size[1], seed=args.seed, gaze_rate=args.gaze_rate)
    synthesize(args.out, opt, ProgressBar(f"rendering {args.scene}"))
    print(f"wrote {args.out} (scene {args.scene}; truth in {args.out / 'truth'}, "
          f"reference images in {args.out / 'references'})")
    return 0


def _section(rec, args: argparse.Namespace) -> tuple[int, int] | None:
    from .errors import ConfigError

    if args.start is None and args.end is None:
        return None
    if args.frames:
        first = int(args.start) if args.start is not None else 0
        stop = int(args.end) + 1 if args.end is not None else rec.frame_count
    else:
        rel = rec.frame_times - rec.frame_times[0]
        first = int(np.searchsorted(rel, args.start, side="left")) if args.start is not None else 0
        stop = int(np.searchsorted(rel, args.end, side="right")) if args.end is not None \
            else rec.frame_count
    if not 0 <= first < stop <= rec.frame_count:
        raise ConfigError(f"section {args.start}..{args.end} holds no frames of the video "
                          f"(0..{rec.frame_count - 1})")
    return first, stop


def _cmd_map(args: argparse.Namespace) -> int:
    from .mapping import AOI, keyframe_setup, load_aois, map_recording, write_result
    from .mapping.cache import default_cache_dir
    from .progress import ProgressBar
    from .readers import open_recording
    from .references import load_reference

    rec = open_recording(args.recording, args.format)
    section = _section(rec, args)
    if args.keyframe is not None:
        name = f"keyframe_{args.keyframe}"
        raw = load_aois(args.aois, [name]) if args.aois else None
        ref, aois = keyframe_setup(rec, args.keyframe, raw)
        refs = [ref]
    else:
        refs = [load_reference(p) for p in args.reference]
        aois = [AOI(a["name"], a["reference"], a["corners"])
                for a in load_aois(args.aois, [r.name for r in refs])] if args.aois else []
    cache = None if args.no_cache else (args.cache_dir or default_cache_dir())
    result = map_recording(rec, refs, aois or None, frames=section, cache_dir=cache,
                           progress=ProgressBar("mapping"))
    write_result(result, args.out, reference_images=args.keyframe is not None)
    counts = result.run["status_counts"]
    total = max(1, sum(counts.values()))
    print(f"mapped {len(result.gaze)} gaze samples at {result.run['frames_per_second']:.1f} "
          f"frames/s: " + ", ".join(f"{k} {v / total:.1%}" for k, v in counts.items()))
    print(f"wrote {args.out}")
    return 0


COMMANDS = {"info": _cmd_info, "map": _cmd_map, "synth": _cmd_synth}


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except CancelledError as exc:
        print(f"gazemap: stopped: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("\ngazemap: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
    except GazemapError as exc:
        print(f"gazemap: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
