"""Render a synthetic recording and its truth (see :mod:`gazemap.synth`)."""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from ..camera import THESIS_CAMERA, CameraModel
from ..errors import ConfigError
from ..ownership import owned_dir
from ..readers.native import write_native
from ..recording import Gaze, Recording
from ..video import VideoWriter
from . import SynthOptions
from .motion import Trajectory
from .render import NONE, PAINTING, PERSON, Renderer, painting_uv, trace
from .scenes import SCENES, Scene, build_scene
from .score import truth_annotations
from .world import Array, Room

SURFACES = {0: "wall", 1: "wall", 2: "wall", 3: "wall", 4: "floor", 5: "ceiling"}


PINHOLE_LENS = CameraModel("pinhole", 1280, 720, THESIS_CAMERA.camera_matrix,
                           np.array([-0.28, 0.09, 0.0004, -0.0003, -0.012]))
"""A radial-tangential lens of about the thesis camera's field of view, for device
formats that carry only that model (Neon, Invisible, Tobii)."""

NEON_LENS = CameraModel("pinhole", 1600, 1200,
                        np.array([[889.715, 0.0, 817.061], [0.0, 889.471, 612.895], [0.0, 0.0, 1.0]]),
                        np.array([-0.13114, 0.10892, -0.000152, -0.000253, -0.000028, 0.17152, 0.05018,
                                  0.02558]))
"""The Neon scene camera of the recording in shared/data (its calibration.bin: 1600x1200,
OpenCV's rational model with 8 coefficients)."""

INVISIBLE_LENS = CameraModel("pinhole", 1088, 1080,
                             np.array([[766.0, 0.0, 543.5], [0.0, 766.0, 539.5], [0.0, 0.0, 1.0]]),
                             np.array([-0.13, 0.11, 0.0, 0.0, 0.0, 0.17, 0.05, 0.026]))
"""A Pupil Invisible-like scene camera, 1088x1080: about its published 82 x 82 degrees
(a focal length of 766 px with this barrel distortion); the shared Invisible recording
carries no calibration, so this one is made up to fit, not measured."""

LENSES = {"fisheye": THESIS_CAMERA, "pinhole": PINHOLE_LENS, "neon": NEON_LENS,
          "invisible": INVISIBLE_LENS}
"""Lenses ``gazemap synth --lens`` renders through, each at its own size unless another is
given (then scaled to it)."""


def synth_camera(opt: SynthOptions) -> CameraModel:
    """The scene camera of a synthetic recording: the lens asked for, at the size asked for."""
    lens = LENSES.get(opt.lens)
    if lens is None:
        raise ConfigError(f"lens must be one of {', '.join(LENSES)}, not {opt.lens!r}")
    return lens.scaled(opt.width or lens.width, opt.height or lens.height)


def _check(opt: SynthOptions) -> None:
    if opt.scene not in SCENES:
        raise ConfigError(f"unknown scene {opt.scene!r} (known: {', '.join(SCENES)})")
    camera = synth_camera(opt)
    width, height = camera.width, camera.height
    if width < 64 or height < 36 or width % 2 or height % 2:
        raise ConfigError("size must be at least 64x36 with even width and height")
    if opt.seconds is not None and not 0.2 <= opt.seconds <= 3600:
        raise ConfigError("seconds must be between 0.2 and 3600")
    if opt.gaze_rate < opt.fps:
        raise ConfigError("the gaze rate must be at least the frame rate")


def make_recording(out: Path, opt: SynthOptions,
                   progress: Callable[[int, int], None] | None = None, force: bool = False) -> Path:
    """Render the recording of ``opt`` as the folder ``out`` (a folder holding files
    gazemap did not write is refused unless ``force``: :mod:`gazemap.ownership`)."""
    _check(opt)
    camera = synth_camera(opt)
    scene, seconds = build_scene(opt.scene, opt.seconds, opt.seed)
    traj = Trajectory(scene.plan, scene.path, seconds, opt.seed)
    rng = np.random.default_rng(opt.seed + 7919)
    n_frames = max(2, int(round(seconds * opt.fps)))
    frame_rel = np.arange(n_frames) / opt.fps + np.r_[0, rng.uniform(-1e-3, 1e-3, n_frames - 1)]
    gaze_rel = np.arange(0.0, n_frames / opt.fps, 1.0 / opt.gaze_rate)
    gaze_rel = gaze_rel + rng.uniform(-2e-4, 2e-4, len(gaze_rel)) + 0.5 / opt.gaze_rate
    with owned_dir(out, "synth", force) as tmp:
        (tmp / "truth").mkdir()
        (tmp / "references").mkdir()
        frames_truth, id_area = _render_video(tmp / "scene.mp4", opt, seconds, frame_rel,
                                              progress)
        gaze, gaze_truth = _make_gaze(scene.room, camera, traj, gaze_rel, opt, rng)
        t0 = opt.start_time
        rec = Recording(tmp / "scene.mp4", frame_rel + t0,
                        Gaze(gaze.timestamps + t0, gaze.xy, gaze.confidence), camera)
        write_native(rec, tmp)
        gaze_truth.insert(0, "timestamp", gaze_rel + t0)
        gaze_truth.to_csv(tmp / "truth" / "gaze.csv", index=False, float_format="%.9f")
        truth_annotations(gaze_truth, t0).to_csv(tmp / "truth" / "annotations.csv", index=False,
                                                 float_format="%.6f")
        frames_truth["area_px"] = id_area
        frames_truth.insert(1, "timestamp", frame_rel[frames_truth["frame"]] + t0)
        frames_truth.to_csv(tmp / "truth" / "frames.csv", index=False, float_format="%.6f")
        _poses(traj, frame_rel, gaze_rel, t0).to_csv(tmp / "truth" / "poses.csv", index=False,
                                                       float_format="%.9f")
        _write_keyframe(tmp / "truth" / "keyframe_aois.json", scene.room, camera, traj,
                        frame_rel, frames_truth)
        for p in scene.room.paintings:
            cv2.imwrite(str(tmp / "references" / f"{p.name}.png"), p.image)
        _write_json(tmp / "truth" / "scene.json", _scene_dict(scene, opt, seconds))
        _write_json(tmp / "meta.json", {"device": "gazemap synth", "source_format": "synthetic",
                                        "scene": opt.scene, "seed": opt.seed})
    return out


def _write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


# ------------------------------------------------------------------------ frames
_STATE: dict[str, Any] = {}
_POOL_MIN_PIXELS = 3e7
"""Fewest pixels a clip renders (width x height x frames) for two worker processes to pay
for their start (count)."""
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _setup(opt: SynthOptions, seconds: float) -> None:
    """Build the scene, trajectory and renderer of ``opt`` in this process."""
    cv2.setNumThreads(1 if _STATE.get("worker") else cv2.getNumThreads())
    scene, _ = build_scene(opt.scene, seconds, opt.seed)
    camera = synth_camera(opt)
    _STATE.update(renderer=Renderer(scene.room, camera, opt.seed), scene=scene, camera=camera,
                  traj=Trajectory(scene.plan, scene.path, seconds, opt.seed), opt=opt,
                  phases=np.random.default_rng([opt.seed, 1]).uniform(0, 2 * np.pi, 2))


def _init_worker(opt: SynthOptions, seconds: float) -> None:
    _STATE["worker"] = True
    _setup(opt, seconds)


def _render_video(path: Path, opt: SynthOptions, seconds: float, frame_rel: Array,
                  progress: Callable[[int, int], None] | None) -> tuple[pd.DataFrame, list[int]]:
    """Render and encode every frame.  Large clips are rendered by two worker processes
    that rebuild the same scene from the options (results do not depend on it)."""
    camera = synth_camera(opt)
    pixels = camera.width * camera.height * len(frame_rel)
    pool = _worker_pool(opt, seconds) if pixels > _POOL_MIN_PIXELS and (os.cpu_count() or 1) > 1 else None
    if pool is None:
        _setup(opt, seconds)
    rows: list[dict[str, Any]] = []
    areas: list[int] = []
    jobs = list(enumerate(frame_rel))
    try:
        results = pool.map(_frame, jobs, chunksize=2) if pool else map(_frame, jobs)
        with VideoWriter(path, camera.width, camera.height, opt.fps, crf=opt.crf) as writer:
            for i, (img, vis, area) in enumerate(results):
                writer.write(img, float(frame_rel[i]))
                rows.extend(vis)
                areas.extend(area)
                if progress is not None:
                    progress(i + 1, len(frame_rel))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        _STATE.clear()
    return pd.DataFrame(rows), areas


_GUARD = re.compile(r"""__name__\s*==\s*['"]__main__['"]""")


def _spawn_safe() -> bool:
    """Whether spawned workers can start: each re-imports the main script, so a script
    that calls synthesize outside an ``if __name__ == "__main__":`` block would start
    workers of its own while it bootstraps, and they would die (a pool of them hangs)."""
    main = sys.modules.get("__main__")
    source = getattr(main, "__file__", None)
    if main is None or source is None or getattr(main, "__spec__", None) is not None:
        return True  # interactive, ``python -c`` or ``python -m``: nothing re-run
    try:
        return bool(_GUARD.search(Path(source).read_text(errors="replace")))
    except OSError:
        return False


def _worker_pool(opt: SynthOptions, seconds: float) -> ProcessPoolExecutor | None:
    """Two spawned workers with the scene built, or None where they cannot start (the
    caller then renders in this process, to the same frames)."""
    if not _spawn_safe():
        return None
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    pool = ProcessPoolExecutor(2, multiprocessing.get_context("spawn"), _init_worker, (opt, seconds))
    try:
        for started in [pool.submit(int) for _ in range(2)]:  # one worker each
            started.result()  # a worker that dies on start breaks the pool here
    except BrokenProcessPool:
        pool.shutdown(cancel_futures=True)
        return None
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return pool


def _frame(job: tuple[int, float]) -> tuple[np.ndarray, list[dict[str, Any]], list[int]]:
    i, t = job
    renderer, scene, camera, traj, opt = (_STATE[k] for k in
                                          ("renderer", "scene", "camera", "traj", "opt"))
    rng = np.random.default_rng([opt.seed, i])
    blur_px = float(traj.angular_speed(np.array([t]))[0]) * opt.exposure * camera.camera_matrix[0, 0]
    n_sub = int(np.clip(np.ceil(blur_px / 2.5), 1, 13)) | 1
    times = t + np.linspace(-opt.exposure / 2, opt.exposure / 2, n_sub) if n_sub > 1 else np.array([t])
    pos, rot = traj.pose(times)
    acc = np.zeros((camera.height, camera.width, 3), np.float32)
    ids = np.zeros((camera.height, camera.width), np.int32)
    for j, ts in enumerate(times):
        img, sid = renderer.render(pos[j], rot[j], float(ts))
        acc += img
        if j == n_sub // 2:
            ids = sid
    img = acc / n_sub
    if n_sub > 1:  # smooth the steps between sub-frames into a continuous smear
        img = cv2.GaussianBlur(img, (0, 0), 0.6 * blur_px / n_sub)
    img = _effects(img, float(t), scene, opt, rng, _STATE["phases"])
    p0, r0 = traj.pose(np.array([t]))
    vis = _visibility(scene.room, camera, p0[0], r0[0], float(t), i)
    area = [int(np.count_nonzero(ids == PAINTING + k)) for k in range(len(scene.room.paintings))]
    return img, vis, area


def _effects(img: np.ndarray, t: float, scene: Scene, opt: SynthOptions,
             rng: np.random.Generator, phases: np.ndarray) -> np.ndarray:
    """Exposure drift, camera flashes (rolling shutter), lens blur, sensor noise."""
    drift = scene.exposure_drift
    gain = 1 + drift * (0.7 * np.sin(2 * np.pi * t / 17 + phases[0])
                        + 0.3 * np.sin(2 * np.pi * t / 5.3 + phases[1]))
    img = img * gain
    for tf in scene.flashes:
        if abs(t - tf) < 0.5 / opt.fps:
            h = img.shape[0]
            r0 = int(h * rng.uniform(0.0, 0.5))
            band = np.zeros((h, 1, 1), np.float32)
            band[r0: r0 + int(h * rng.uniform(0.4, 0.9))] = float(rng.uniform(0.5, 0.85))
            img = img + (255 - img) * band
    sigma = 0.5 * synth_camera(opt).width / 1280
    if sigma > 0.3:
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigma)
    img = img + rng.standard_normal(img.shape, dtype=np.float32) * np.float32(scene.noise_sigma)
    return np.clip(img, 0, 255).astype(np.uint8)


def _visibility(room: Room, camera: CameraModel, pos: Array, rot: Array, t: float,
                frame: int, n: int = 12) -> list[dict[str, Any]]:
    """Share of each painting in view and unoccluded, from a grid of its points."""
    g = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(g, g)
    out = []
    for k, p in enumerate(room.paintings):
        face = room.faces[p.wall]
        pts = face.point(p.s0 + uu.ravel() * p.width, p.t0 + vv.ravel() * p.height)
        raw = camera.raw_from_rays((pts - pos) @ rot)
        in_view = _inside(raw, camera)
        dirs = (pts - pos) / np.linalg.norm(pts - pos, axis=1, keepdims=True)
        seen = trace(room, pos, dirs, t).surface == PAINTING + k
        out.append({"frame": frame, "reference": p.name, "in_view_fraction": in_view.mean(),
                    "visible_fraction": (in_view & seen).mean()})
    return out


def _inside(raw: Array, camera: CameraModel) -> np.ndarray:
    ok = np.isfinite(raw).all(axis=1)
    x, y = np.where(ok, raw[:, 0], -1e9), np.where(ok, raw[:, 1], -1e9)
    return ok & (x >= -0.5) & (x <= camera.width - 0.5) & (y >= -0.5) & (y <= camera.height - 0.5)


# ------------------------------------------------------------------------ gaze
def _make_gaze(room: Room, camera: CameraModel, traj: Trajectory, t: Array, opt: SynthOptions,
               rng: np.random.Generator) -> tuple[Gaze, pd.DataFrame]:
    pos, rot = traj.pose(t)
    d_world = traj.gaze_world(t)
    d_cam = np.einsum("nji,nj->ni", rot, d_world)
    eye_deg = np.degrees(np.arccos(np.clip(d_cam[:, 2], -1, 1)))
    noisy = d_cam + rng.normal(0, np.radians(opt.gaze_noise_deg), d_cam.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    xy = camera.raw_from_rays(noisy)
    conf = rng.uniform(0.8, 1.0, len(t))
    low = rng.random(len(t)) < opt.low_confidence_share
    for start in np.arange(rng.uniform(1, 3), t[-1], 4.0):  # blinks of ~120 ms
        low |= (t >= start) & (t < start + 0.12)
    conf[low] = rng.uniform(0.0, 0.5, low.sum())
    xy[low] += rng.normal(0, 0.08 * camera.width, (low.sum(), 2))
    truth = _gaze_truth(room, camera, pos, rot, xy, t)
    truth["eye_in_head_deg"] = eye_deg
    return Gaze(t, np.nan_to_num(xy, nan=-1.0), conf), truth


def _gaze_truth(room: Room, camera: CameraModel, pos: Array, rot: Array, xy: Array,
                t: Array) -> pd.DataFrame:
    """What the observed gaze ray of every sample lands on."""
    rays = camera.rays_from_raw(np.nan_to_num(xy, nan=-1e6))
    ok = np.isfinite(rays).all(axis=1) & _inside(np.nan_to_num(xy, nan=-1e6), camera)
    dirs = np.einsum("nij,nj->ni", rot, np.where(ok[:, None], rays, [0.0, 0.0, 1.0]))
    surface = np.full(len(t), NONE, np.int32)
    hidden = np.full(len(t), -1, np.int32)
    idx, u, v = np.full(len(t), -1, np.int32), np.full(len(t), np.nan), np.full(len(t), np.nan)
    bare = Room(room.width, room.depth, room.height, room.paintings, ())
    for i in np.nonzero(ok)[0]:
        hits = trace(room, pos[i], dirs[i: i + 1], float(t[i]))
        surface[i] = hits.surface[0]
        k, uu, vv = painting_uv(room, hits)
        idx[i], u[i], v[i] = k[0], uu[0], vv[0]
        if surface[i] >= PERSON and room.people:
            hidden[i] = painting_uv(bare, trace(bare, pos[i], dirs[i: i + 1], float(t[i])))[0][0]
    names = np.array([p.name for p in room.paintings] + [""], dtype=object)
    ref_w = np.array([p.image.shape[1] for p in room.paintings] + [1], dtype=np.float64)
    ref_h = np.array([p.image.shape[0] for p in room.paintings] + [1], dtype=np.float64)
    return pd.DataFrame({
        "aoi": names[idx], "aoi_x": u, "aoi_y": v,
        "ref_x": u * ref_w[idx] - 0.5, "ref_y": v * ref_h[idx] - 0.5,
        "surface": [_surface_name(int(s)) for s in surface], "hidden_aoi": names[hidden],
    })


def _surface_name(s: int) -> str:
    if s >= PERSON:
        return "person"
    if s >= PAINTING:
        return "painting"
    return SURFACES.get(int(s), "none")


# ------------------------------------------------------------------------ the rest
def _poses(traj: Trajectory, frame_rel: Array, gaze_rel: Array, t0: float) -> pd.DataFrame:
    parts = []
    for kind, t in (("frame", frame_rel), ("gaze", gaze_rel)):
        pos, rot = traj.pose(t)
        df = pd.DataFrame({"timestamp": t + t0, "kind": kind, "x": pos[:, 0], "y": pos[:, 1],
                           "z": pos[:, 2]})
        for i in range(3):
            for j in range(3):
                df[f"r{i}{j}"] = rot[:, i, j]
        parts.append(df)
    return pd.concat(parts, ignore_index=True)


def _write_keyframe(path: Path, room: Room, camera: CameraModel, traj: Trajectory,
                    frame_rel: Array, frames: pd.DataFrame) -> None:
    """The calmest frame showing the most paintings whole, with their corners."""
    whole = frames[frames["visible_fraction"] >= 1.0].groupby("frame").size()
    speed = traj.angular_speed(frame_rel)
    if whole.empty:
        _write_json(path, {"keyframe": None, "aois": []})
        return
    score = whole.to_numpy() * 10.0 - np.degrees(speed[whole.index.to_numpy()]) / 10.0
    key = int(whole.index[int(np.argmax(score))])
    pos, rot = traj.pose(frame_rel[key: key + 1])
    aois = []
    for p in room.paintings:
        row = frames[(frames["frame"] == key) & (frames["reference"] == p.name)]
        if row.empty or float(row["visible_fraction"].iloc[0]) < 1.0:
            continue
        corners = camera.raw_from_rays((room.painting_corners(p) - pos[0]) @ rot[0])
        aois.append({"name": p.name, "corners": corners.round(4).tolist()})
    _write_json(path, {"keyframe": key, "aois": aois})


def _scene_dict(scene: Scene, opt: SynthOptions, seconds: float) -> dict[str, Any]:
    room = scene.room
    return {
        "scene": scene.name, "seed": opt.seed, "seconds": seconds,
        "size": [synth_camera(opt).width, synth_camera(opt).height], "fps": opt.fps,
        "gaze_rate": opt.gaze_rate,
        "start_time": opt.start_time,
        "room": {"width": room.width, "depth": room.depth, "height": room.height},
        "paintings": [{"name": p.name, "wall": p.wall, "width_m": p.width, "height_m": p.height,
                       "reference_size": [p.image.shape[1], p.image.shape[0]],
                       "corners_world": room.painting_corners(p).tolist()}
                      for p in room.paintings],
        "people": [{"start": q.start.tolist(), "direction": q.direction.tolist(),
                    "speed": q.speed, "t_start": q.t_start + opt.start_time,
                    "t_end": q.t_end + opt.start_time} for q in room.people],
        "flashes": [f + opt.start_time for f in scene.flashes],
        "dwells": [{"target": None if d.target is None else room.paintings[d.target].name,
                    "start": d.start + opt.start_time, "end": d.end + opt.start_time,
                    "fixations": len(d.fixations)} for d in scene.plan],
    }
