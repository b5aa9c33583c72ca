"""Frames rendered with known homographies for the default method's tests: textures,
smooth and blob pictures, smeared and half-hidden views, and the context each step
reads."""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np

from gazemap.camera import CameraModel
from gazemap.geometry import apply
from gazemap.lattice import RawLattice
from gazemap.references import Reference
from gazemap.tracking.config import TrackerConfig
from gazemap.tracking.points import seed_confirmed
from gazemap.tracking.prepared import PreparedReference, prepare_reference
from gazemap.tracking.state import LOST, REGISTERED, TRACKED, ChunkState, Context, RefState

SUPER = 4  # supersampling of the rendered frame
FOLLOWED_FRAME_FROM_REF = np.array([[0.4, 0.01, 400.0], [-0.004, 0.4, 200.0], [1e-5, 0.0, 1.0]])
NUDGE = np.array([[1, 0, 1.5], [0, 1, -1.0], [0, 0, 1.0]])
"""1.5, 1 px off in the frame."""


def context(camera: CameraModel | None = None, config: TrackerConfig = TrackerConfig()) -> Context:
    """What the steps read, for ``camera`` (an ideal 1280x720 one by default)."""
    camera = camera or CameraModel.ideal(1280, 720)
    p = camera.undistorted_camera_matrix(1.0)
    return Context(camera, p, config, RawLattice(camera, p))


def noise_texture(size: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0, 255, (size, size)).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 3.0) * 4 - 384, 0, 255).astype(np.uint8)


def smooth_texture(size: int, seed: int = 5) -> np.ndarray:
    """A dark, smooth, low-contrast picture (few and weak corners), like the retina."""
    rng = np.random.default_rng(seed)
    n = cv2.GaussianBlur(rng.uniform(0, 255, (size, size)).astype(np.float32), (0, 0), 10.0)
    return np.clip(60 + 12 * (n - n.mean()) / n.std(), 0, 255).astype(np.uint8)


def render(ref: np.ndarray, frame_from_ref: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The reference seen through ``frame_from_ref``, area-sampled (no aliasing): drawn at
    SUPER times the size (frame pixel x is super pixel SUPER x + (SUPER - 1) / 2)."""
    c = (SUPER - 1) / 2
    up = np.array([[SUPER, 0, c], [0, SUPER, c], [0, 0, 1.0]])
    big = cv2.warpPerspective(ref, up @ frame_from_ref, (size[0] * SUPER, size[1] * SUPER),
                              flags=cv2.INTER_LINEAR, borderValue=(90,))
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)


def slanted(scale: float) -> np.ndarray:
    """``frame_from_ref`` of the texture at ``scale``, slightly rotated and slanted."""
    return np.array([[scale, 0.02 * scale, 300.0], [-0.01 * scale, scale, 150.0], [2e-5, 1e-5, 1.0]])


def texture_context(config: TrackerConfig = TrackerConfig()) -> tuple[Context, PreparedReference]:
    """The context of an ideal 1280x720 camera, and ``noise_texture(512)`` prepared."""
    return context(config=config), prepare_reference(Reference("tex", noise_texture(512)), config)


def followed_chunk(ctx: Context, gray: np.ndarray) -> ChunkState:
    """A chunk's state whose view has seen ``gray`` (no motion yet)."""
    chunk = ChunkState.new(ctx)
    chunk.gate.update(gray)
    return chunk


def occluded_texture(frame_from_ref: np.ndarray) -> np.ndarray:
    """``noise_texture(512)`` rendered at ``frame_from_ref`` with a small textured blob in
    front of it at x 380-410, y 200-240 (too small to spoil a dense alignment)."""
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    noise = np.random.default_rng(7).uniform(0, 255, (40, 30)).astype(np.float32)
    blob = cv2.GaussianBlur(noise, (0, 0), 1.5)
    gray[200:240, 380:410] = np.clip((blob - blob.mean()) * 3 + 120, 0, 255).astype(np.uint8)
    return gray


def off_the_blob(raw: np.ndarray) -> bool:
    x, y = raw.reshape(-1, 2).T
    return len(x) >= 100 and not np.any((x >= 378) & (x < 412) & (y >= 198) & (y < 242))


def drifted_view(texture, noise_seed: int = 1, scale: float = 0.5
                 ) -> tuple[Context, PreparedReference, np.ndarray, np.ndarray, np.ndarray, RefState]:
    """The context, the prepared ``texture(512)``, its ``frame_from_ref``, a frame of it in
    a corner of the view where vignetting shades the picture (with sensor noise), the
    true frame points of its tracked points, and a tracked state whose points have
    drifted (0.4, 0.3 px one way and 0.3 px of noise)."""
    ref = texture(512)
    frame_from_ref = slanted(scale)
    frame_from_ref[:2, 2] = 80.0, 60.0
    prepared = prepare_reference(Reference("pic", ref), TrackerConfig())
    yy, xx = np.mgrid[0:720, 0:1280]
    vignette = 1 - 0.35 * ((xx - 640) ** 2 + (yy - 360) ** 2) / (640**2 + 360**2)
    rng = np.random.default_rng(noise_seed)
    shaded = render(ref, frame_from_ref, (1280, 720)) * vignette + rng.normal(0, 2.0, (720, 1280))
    gray = cv2.GaussianBlur(np.clip(shaded, 0, 255).astype(np.uint8), (0, 0), 0.5)
    ref_pts = np.array([[x, y] for x in range(30, 490, 30) for y in range(30, 490, 30)], np.float64)
    raw = apply(frame_from_ref, ref_pts) + [0.4, -0.3] + rng.normal(0, 0.3, ref_pts.shape)
    h = cv2.findHomography(raw, ref_pts)[0]
    state = RefState(ref_from_undistorted=h, raw=raw.astype(np.float32).reshape(-1, 1, 2), ref=ref_pts)
    return context(), prepared, frame_from_ref, gray, raw, state


def off_px(state: RefState, frame_from_ref: np.ndarray) -> float:
    """Largest distance (frame px) of four points of the picture from their true place."""
    q = np.array([[256.0, 256.0], [100.0, 100.0], [400.0, 400.0], [100.0, 400.0]])
    return float(np.linalg.norm(apply(state.ref_from_undistorted, apply(frame_from_ref, q)) - q,
                                axis=1).max() * 0.5)


def off_ref_px(h: np.ndarray, frame_from_ref: np.ndarray, q: np.ndarray) -> float:
    """Largest distance (reference px) of reference points ``q`` from where ``h``
    (``ref_from_undistorted``) puts them when seen through ``frame_from_ref``."""
    return float(np.linalg.norm(apply(h, apply(frame_from_ref, q)) - q, axis=1).max())


def blobs(w: int = 384, h: int = 300, seed: int = 2) -> np.ndarray:
    """A picture of alike bright discs in rows on a dark ground (the coins): its keypoints
    look alike, so the ratio test rejects most of their matches."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 40, np.uint8)
    for y in np.linspace(45, h - 45, 4):
        for x in np.linspace(40, w - 40, 6):
            r = int(rng.integers(17, 23))
            cv2.circle(img, (int(x), int(y)), r, int(rng.integers(170, 230)), -1, cv2.LINE_AA)
            cv2.circle(img, (int(x), int(y)), r // 2, int(rng.integers(120, 160)), 2, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def soft(w: int = 384, h: int = 300) -> np.ndarray:
    """A soft picture: one broad bright glow on a dark ground, nothing sharp in it."""
    y, x = np.mgrid[0:h, 0:w]
    return (60 + 120 * np.exp(-((x - w / 2) ** 2 + (y - h / 2) ** 2) / (2 * 110.0**2))).astype(np.uint8)


def smeared_view(picture: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """A 1280x720 frame of a pale, mottled wall with ``picture`` (384x300) 192 px wide on
    it (or nothing), smeared by 18 px of horizontal motion, and ``frame_from_ref``."""
    frame_from_ref = np.array([[0.5, 0.004, 760.0], [-0.003, 0.5, 230.0], [0.0, 0.0, 1.0]])
    wall = cv2.resize(np.random.default_rng(5).uniform(120, 180, (9, 16)).astype(np.float32),
                      (1280, 720), interpolation=cv2.INTER_CUBIC).astype(np.uint8)
    gray = wall
    if picture is not None:
        big = render(picture, frame_from_ref, (1280, 720))
        white = np.full(picture.shape, 255, np.uint8)
        inside = render(white, frame_from_ref, (1280, 720)).astype(np.float32) / 255
        gray = (big * inside + wall * (1 - inside)).astype(np.uint8)
    return cv2.filter2D(gray, -1, np.full((1, 18), 1 / 18, np.float32)), frame_from_ref


def picture_context(picture, config: TrackerConfig = TrackerConfig(), shown: bool = True) -> tuple[
        Context, ChunkState, PreparedReference, np.ndarray, np.ndarray]:
    """The context for ``picture()`` with ``config``, and ``smeared_view`` of it (of the
    bare wall where not ``shown``): context, a chunk that has seen the frame, the prepared
    picture, the frame and ``frame_from_ref``."""
    ctx = context(config=config)
    prepared = prepare_reference(Reference("picture", picture()), config)
    gray, frame_from_ref = smeared_view(picture() if shown else None)
    return ctx, followed_chunk(ctx, gray), prepared, gray, frame_from_ref


def blob_context(picture: bool, step: float, config: TrackerConfig = TrackerConfig()) -> tuple[
        Context, ChunkState, PreparedReference, np.ndarray, np.ndarray, np.ndarray]:
    """``picture_context`` of the blobs, the view having moved ``step`` px (horizontally)
    since the last frame; and a gaze point on the picture (or where it would be)."""
    ctx, chunk, prepared, gray, frame_from_ref = picture_context(blobs, config, shown=picture)
    chunk.gate.step = np.array([step, 0.0])
    gaze = apply(frame_from_ref, np.array([[250.0, 120.0]]))[0]
    return ctx, chunk, prepared, gray, frame_from_ref, gaze


def half_hidden(frame_from_ref: np.ndarray, hidden: float, smear: float = 0.0) -> np.ndarray:
    """``noise_texture(512)`` seen through ``frame_from_ref`` with the left ``hidden`` share
    of it covered by a smooth shade (someone in front), smeared by ``smear`` px of
    horizontal motion."""
    gray = render(noise_texture(512), frame_from_ref, (1280, 720))
    left = apply(frame_from_ref, np.array([[0.0, 256.0], [512.0, 256.0]]))[:, 0]
    edge = int(round(left[0] + hidden * (left[1] - left[0])))
    gray[:, :edge] = np.tile(np.linspace(60, 100, edge), (720, 1)).astype(np.uint8)
    if smear >= 2:
        n = int(round(smear))
        gray = cv2.filter2D(gray, -1, np.full((1, n), 1 / n, np.float32))
    return gray


def chunk_with(ctx: Context, gaze_frames: int, motion: np.ndarray | None = None,
               motion_frames: int = 0) -> ChunkState:
    """A chunk's state after ``gaze_frames`` frames without gaze, and with the view's
    ``motion`` (px, a vector) into each of its last ``motion_frames``."""
    chunk = ChunkState.new(ctx)
    chunk.gaze_history.extend([None] * gaze_frames)
    if motion is not None:
        chunk.view_motion.extend([np.asarray(motion, float)] * motion_frames)
    return chunk


def settle_scene(start: int, step: float = 40.0) -> tuple[
        Context, ChunkState, PreparedReference, RefState, deque, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Frames 0..5 of the texture moving ``step`` px a frame, registered at ``start`` and at
    5 at their true poses; the frames between tracked by homographies whose points slid
    2 px more on the picture with each frame."""
    ctx, prepared = texture_context()
    poses = [np.array([[1.0, 0.0, step * j], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ FOLLOWED_FRAME_FROM_REF
             for j in range(6)]
    chunk = chunk_with(ctx, 0, np.array([step, 0.0]), 6)
    history = deque([render(noise_texture(512), pose, (1280, 720)) for pose in poses], maxlen=31)
    slid = [np.array([[1.0, 0.0, 2.0 * (j - start)], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) for j in range(6)]
    hs = np.array([s @ np.linalg.inv(pose) for s, pose in zip(slid, poses, strict=True)])
    st = np.array([LOST] * start + [REGISTERED] + [TRACKED] * (4 - start) + [REGISTERED], np.int8)
    state = RefState(ref_from_undistorted=np.linalg.inv(poses[5]))
    seed_confirmed(ctx, prepared, state, history[-1])
    return ctx, chunk, prepared, state, history, hs, st, poses
