"""The ``gazemap`` command line: argument parsing and printing only."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ._cli_args import parser
from .errors import CancelledError, GazemapError

__all__ = ["main"]


def _open(args: argparse.Namespace):
    from .readers import open_recording
    from .readers.generic import parse_columns, read_generic

    if args.gaze is not None or args.video is not None:
        if args.gaze is None or args.video is None or args.recording is not None:
            raise GazemapError("give either a recording folder or both --gaze and --video")
        return read_generic(args.gaze, args.video, args.camera, parse_columns(args.columns),
                            args.time_unit, args.coords, args.origin, args.offset)
    if args.recording is None:
        raise GazemapError("a recording folder is required (or --gaze and --video)")
    return open_recording(args.recording, args.format)


def _cmd_info(args: argparse.Namespace) -> int:
    from .recording import describe

    rec = _open(args)
    summary, problems = describe(rec)
    labels = {
        "video": "video", "size": "size", "duration_s": "duration", "frames": "frames",
        "frame_rate_hz": "frame rate", "gaze_samples": "gaze samples", "gaze_rate_hz": "gaze rate",
        "low_confidence_share": "low confidence", "camera_model": "camera model",
        "device": "device", "format": "format", "clock": "clock",
        "clock_offset_s": "gaze offset", "gaze_start_s": "gaze starts", "gaze_file": "gaze file",
    }
    units = {"duration_s": " s", "frame_rate_hz": " Hz", "gaze_rate_hz": " Hz",
             "clock_offset_s": " s (shift applied to put gaze on the video clock)",
             "gaze_start_s": " s after the first frame"}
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

    width, height = args.size or (0, 0)
    opt = SynthOptions(scene=args.scene, seconds=args.seconds, width=width, height=height,
                       seed=args.seed, gaze_rate=args.gaze_rate, lens=args.lens)
    synthesize(args.out, opt, ProgressBar(f"rendering {args.scene}"), force=args.force)
    print(f"wrote {args.out} (scene {args.scene}; truth in {args.out / 'truth'}, "
          f"reference images in {args.out / 'references'})")
    return 0


def _section(rec, args: argparse.Namespace) -> tuple[int, int] | None:
    from .recording import section_frames

    return section_frames(rec, args.start, args.end, args.frames)


def _cmd_map(args: argparse.Namespace) -> int:
    from .mapping import MapConfig, load_aois, map_keyframe, map_recording, planned_files
    from .mapping.aoi import reference_aois
    from .mapping.cache import default_cache_dir
    from .ownership import check_folder
    from .progress import ProgressBar
    from .recording import check_clock
    from .references import load_reference

    rec = _open(args)
    _warn(rec)
    check_clock(rec)  # before any work
    section = _section(rec, args)
    keep = _inputs(rec, args)
    names = [p.stem for p in args.reference] if args.reference else [f"keyframe_{args.keyframe}"]
    check_folder(args.out, "map", args.force, planned_files(names), keep)  # before the work
    cache = None if args.no_cache else (args.cache_dir or default_cache_dir())
    if args.method == "chain":
        from .mapping.chain import map_chain

        if args.keyframe is None:
            raise GazemapError("the chain method maps onto a keyframe: give --keyframe N")
        name = f"keyframe_{args.keyframe}"
        raw = load_aois(args.aois, [name]) if args.aois else None
        result = map_chain(rec, args.keyframe, raw, frames=section, cache_dir=cache,
                           progress=ProgressBar("chaining"), config=MapConfig(occlusion_check=args.occlusion))
        return _written(result, args, keep)
    config = MapConfig(workers=args.workers, occlusion_check=args.occlusion)
    if args.keyframe is not None:
        name = f"keyframe_{args.keyframe}"
        raw = load_aois(args.aois, [name]) if args.aois else None
        result = map_keyframe(rec, args.keyframe, raw, frames=section, cache_dir=cache,
                              progress=ProgressBar("mapping"), config=config)
        return _written(result, args, keep)
    refs = [load_reference(p) for p in args.reference]
    aois = reference_aois(args.aois, [r.name for r in refs]) if args.aois else None
    result = map_recording(rec, refs, aois, frames=section, cache_dir=cache,
                           progress=ProgressBar("mapping"), config=config)
    return _written(result, args, keep)


def _warn(rec) -> None:
    """Print what the reader warned of and what looks implausible, one line each."""
    from .recording import describe

    for problem in describe(rec)[1]:
        if problem.kind in ("reader", "gaze_rate", "gaze_spread"):
            print(f"gazemap: warning: {problem.message}", file=sys.stderr)


def _inputs(rec, args: argparse.Namespace) -> list[Path]:
    """The files a mapping reads, which its output must never replace: the recording's
    own files, the video, the gaze and camera files, the references and the AOIs."""
    root = Path(rec.metadata.get("root", rec.video_path.parent))
    files = [p for p in root.iterdir() if p.is_file()] if root.is_dir() else []
    named = [rec.video_path, args.aois, args.gaze, args.camera, *(args.reference or [])]
    return files + [Path(p) for p in named if p is not None]


def _written(result, args: argparse.Namespace, keep: list[Path]) -> int:
    from .mapping import write_result

    out = args.out
    write_result(result, out, args.force, keep)
    counts = result.run["status_counts"]
    total = max(1, sum(counts.values()))
    print(f"mapped {len(result.gaze)} gaze samples at {result.run['frames_per_second']:.1f} "
          f"frames/s: " + ", ".join(f"{k} {v / total:.1%}" for k, v in counts.items()))
    for hint in result.run.get("hints", []):
        print(f"gazemap: note: {hint}", file=sys.stderr)
    planes = result.run.get("planes", {})
    if len(planes) > 1:  # keyframe mode: where each ROI's plane was found
        print("planes located in: " + ", ".join(f"{name} {v['share_of_frames_located']:.1%} of frames"
                                                for name, v in planes.items()))
    print(f"wrote {out}")
    return 0


def _cmd_precompute(args: argparse.Namespace) -> int:
    from .mapping.cache import default_cache_dir
    from .mapping.chain import precompute
    from .progress import ProgressBar

    rec = _open(args)
    cache = args.cache_dir or default_cache_dir()
    n = precompute(rec, cache, progress=ProgressBar("precomputing"))
    print(f"{n} frame-pair matrices cached in {cache / 'chain'}")
    return 0


def _analysis(out: Path, method: str = "ivt"):
    from .analysis import AnalysisConfig, FixationConfig, analyze
    from .mapping import read_result

    result = read_result(out)
    return result, analyze(result, AnalysisConfig(fixations=FixationConfig(method=method)))


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .analysis import write_analysis
    from .viz import HeatmapConfig, write_heatmaps

    result, analysis = _analysis(args.out, args.fixations)
    written = write_analysis(analysis, args.out, result.run.get("first_frame_time"))
    written += write_heatmaps(result, analysis, args.out, HeatmapConfig(sigma_px=args.sigma))
    print(f"{len(analysis.fixations)} fixations ({args.fixations})")
    print(analysis.aoi_metrics.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {len(written)} files in {args.out}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from .export import result_tables, write_eyetrace, write_tables

    result, analysis = _analysis(args.out)
    folder = args.to or args.out / "export" / args.fmt
    if args.fmt == "eyetrace":
        paths = write_eyetrace(result, folder)
    else:
        extra = {"fixations": analysis.fixations, "aoi_metrics": analysis.aoi_metrics}
        paths = write_tables(result_tables(result, extra), folder, args.fmt)
    print(f"wrote {len(paths)} {args.fmt} files in {folder}")
    return 0


def _cmd_video(args: argparse.Namespace) -> int:
    from .mapping import read_result
    from .progress import ProgressBar
    from .readers import reopen
    from .viz import write_chain_video, write_reference_video, write_scene_video

    result = read_result(args.out)
    chain = result.run.get("method") == "chain"
    if args.kind in ("scene", "chain", "all"):
        rec = reopen(result.run, args.recording, args.format)
        if args.kind in ("scene", "all"):
            path = write_scene_video(result, rec, args.out / "scene_video.mp4", ProgressBar("scene video"))
            print(f"wrote {path}")
        if args.kind == "chain" or (args.kind == "all" and chain):
            path = write_chain_video(result, rec, args.out / "chain_tracking.mp4",
                                     ProgressBar("tracking video"))
            print(f"wrote {path}")
    if args.kind in ("reference", "all"):
        for ref in result.references:
            path = write_reference_video(result, ref.name, args.out / ref.name / "reference_view.mp4",
                                         progress=ProgressBar(f"{ref.name} view"))
            print(f"wrote {path}")
    return 0


def _cmd_heatmap(args: argparse.Namespace) -> int:
    from .mapping import read_result
    from .viz import HeatmapConfig, aggregate_heatmap, write_png

    if args.by == "fixations":
        results = [_analysis(o) for o in args.outs]
    else:
        results = [(read_result(o), None) for o in args.outs]
    img = aggregate_heatmap(results, args.reference, HeatmapConfig(sigma_px=args.sigma))
    used = 0
    for out, (result, _) in zip(args.outs, results, strict=True):
        if any(r.name == args.reference for r in result.references):
            used += 1
        else:
            print(f"gazemap: warning: {out}: no reference named {args.reference!r}: left out",
                  file=sys.stderr)
    write_png(img, args.out)
    print(f"wrote {args.out} ({args.reference}, {used} recording(s), by {args.by})")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import json

    from .analysis import check_annotations, evaluate, read_annotations
    from .mapping import read_result

    result, annotations = read_result(args.out), read_annotations(args.annotations)
    for warning in check_annotations(result, annotations, args.frames):
        print(f"gazemap: warning: {warning}", file=sys.stderr)
    table = evaluate(result, annotations, args.unit, args.frames)
    if args.json:
        print(json.dumps(json.loads(table.to_json(orient="records")), indent=2))
        return 0
    shown = table.copy()
    for col in ("precision", "recall", "true_negative_rate", "balanced_accuracy",
                "predicted_positive_rate"):
        shown[col] = shown[col].map(lambda v: "" if v != v else f"{100 * v:.2f}%")
    print(f"unit: {args.unit}")
    print(shown.to_string(index=False))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .viz import write_report

    result, analysis = _analysis(args.out)
    path = write_report(result, analysis, args.to or args.out / "report.html")
    print(f"wrote {path}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibrate import CalibrationConfig, calibrate_video, write_camera
    from .progress import ProgressBar

    cfg = CalibrationConfig(board=args.board, square=args.square, fisheye=args.fisheye,
                            max_views=args.max_views)
    cal = calibrate_video(args.video, cfg, ProgressBar("scanning", unit="frames"))
    out = write_camera(cal.camera, args.out or args.video.with_name("camera.json"))
    k = cal.camera.camera_matrix
    print(f"{cal.camera.model} model from {cal.views} views ({cal.candidates} frames examined): "
          f"RMS reprojection error {cal.rms:.3f} px, coverage {cal.coverage:.0%} of the image")
    print(f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f}; "
          f"distortion {', '.join(f'{v:.5f}' for v in cal.camera.dist_coeffs)}")
    print(f"wrote {out}")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    import json

    from .batch import dry_run_lines, plan_study, read_study, run_study

    study = read_study(args.study)
    if args.dry_run:
        for line in dry_run_lines(plan_study(study, args.out)):
            print(line)
        return 0
    run = run_study(study, args.out, workers=args.workers, scheduler=args.scheduler, force=args.force)
    minutes = run.planned.minutes
    mapped = [n for n in minutes if n not in run.failures]
    print(f"study: {len(minutes) + len(run.planned.failures)} recordings, {len(mapped)} mapped, "
          f"{len(run.failures)} failed; {sum(minutes[n] for n in mapped):.1f} minutes of video")
    shares = json.loads((args.out / "summary.json").read_text()).get("share_mapped", {}) \
        if (args.out / "summary.json").is_file() else {}
    for name in minutes:
        if name in shares:
            print(f"  {name}: {minutes[name]:.1f} min, {shares[name]:.1%} of samples mapped")
    for name, error in run.failures.items():
        print(f"  {name}: failed: {error}")
    print(f"ran {len(run.ran)} tasks ({len(run.skipped)} done before) in {run.seconds:.1f} s"
          + (f", {run.frames / run.seconds:.1f} frames/s registered" if run.frames and run.seconds else ""))
    print(f"wrote {args.out}")
    return 1 if run.failures else 0


def _cmd_ui(args: argparse.Namespace) -> int:
    from .ui.server import serve

    folders = args.folders or [Path.cwd()]
    for folder in folders:
        if not folder.is_dir():
            raise GazemapError("not a folder", folder)
    serve(folders, args.port, open_browser=not args.no_browser)
    return 0


COMMANDS = {
    "info": _cmd_info, "map": _cmd_map, "precompute": _cmd_precompute, "synth": _cmd_synth,
    "calibrate": _cmd_calibrate, "analyze": _cmd_analyze, "export": _cmd_export, "video": _cmd_video,
    "heatmap": _cmd_heatmap, "evaluate": _cmd_evaluate, "report": _cmd_report, "batch": _cmd_batch,
    "ui": _cmd_ui,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv``; returns the exit code: 0 done, 2 bad input (one line on
    stderr naming the file and the problem), 130 stopped by the user."""
    args = parser().parse_args(argv)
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
