"""Geometry and textures of a synthetic gallery room.

World frame: X east, Y down (the floor is ``Y = 0``, the ceiling ``Y = -height``),
Z north, metres.  Every surface is a :class:`Plane` with an origin and two in-plane unit
axes ``u`` (along) and ``v`` (down or north); local coordinates ``(s, t)`` are metres
along them.  Normals point into the room, towards the viewer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class Plane:
    """A plane in the world through ``origin`` spanned by ``u`` and ``v`` (m): a picture's own
    axes."""
    origin: Array
    u: Array
    v: Array

    @property
    def normal(self) -> Array:
        """The plane's unit normal (v x u: towards the viewer of a picture on a wall)."""
        n = np.cross(self.v, self.u)
        return n / np.linalg.norm(n)

    def point(self, s: Array, t: Array) -> Array:
        """World points, shape (N, 3), of local coordinates."""
        return self.origin + np.multiply.outer(s, self.u) + np.multiply.outer(t, self.v)

    def local(self, points: Array) -> tuple[Array, Array]:
        """The local coordinates along ``u`` and ``v`` of world ``points`` on the plane."""
        rel = points - self.origin.astype(points.dtype)
        return rel @ self.u.astype(points.dtype), rel @ self.v.astype(points.dtype)

    def hit(self, origin: Array, dirs: Array) -> Array:
        """Ray parameter of each ray's hit with the plane from the front (inf if none)."""
        denom = dirs @ self.normal
        dist = (self.origin - origin) @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = dist / denom
        return np.where((denom < -1e-9) & (t > 0), t, np.inf)


@dataclass(frozen=True)
class Painting:
    """A framed picture on a wall; ``image`` (BGR) is also its reference image."""

    name: str
    wall: int
    s0: float
    t0: float
    width: float
    image: Image = field(repr=False)
    frame_width: float = 0.06

    @property
    def height(self) -> float:
        """The painting's height on the wall (m), from its width and the image's aspect."""
        h, w = self.image.shape[:2]
        return self.width * h / w

    def contains(self, s: Array, t: Array) -> NDArray[np.bool_]:
        """Which wall coordinates (``s``, ``t``; m) fall on the painting."""
        return (s >= self.s0) & (s < self.s0 + self.width) & (t >= self.t0) & (t < self.t0 + self.height)

    def uv(self, s: Array, t: Array) -> tuple[Array, Array]:
        """Painting coordinates 0..1 (u right, v down)."""
        return (s - self.s0) / self.width, (t - self.t0) / self.height


@dataclass(frozen=True)
class Person:
    """A flat figure walking parallel to a wall between the viewer and it."""

    start: Array  # floor point at t_start, metres
    direction: Array  # unit, horizontal
    speed: float
    t_start: float
    t_end: float
    texture: NDArray[np.uint8] = field(repr=False)  # BGRA
    width: float = 0.55
    height: float = 1.75

    def plane(self, time: float) -> Plane | None:
        """The plane of the person walking past at ``time`` (s), or None while they are out of
        the room."""
        if not self.t_start <= time <= self.t_end:
            return None
        centre = self.start + self.direction * self.speed * (time - self.t_start)
        origin = centre - self.direction * self.width / 2 + np.array([0.0, -self.height, 0.0])
        return Plane(origin, self.direction.copy(), np.array([0.0, 1.0, 0.0]))


@dataclass(frozen=True)
class Room:
    """A synthetic room: its size (m), the paintings on its walls, the people walking through
    it, and the seed of its walls' texture."""
    width: float  # along X
    depth: float  # along Z
    height: float
    paintings: tuple[Painting, ...]
    people: tuple[Person, ...] = ()
    wall_seed: int = 0

    @property
    def faces(self) -> tuple[Plane, ...]:
        """North, east, south, west walls, floor, ceiling."""
        w, d, h = self.width, self.depth, self.height
        x, y, z = np.eye(3)
        return (
            Plane(np.array([0.0, -h, d]), x, y),
            Plane(np.array([w, -h, d]), -z, y),
            Plane(np.array([w, -h, 0.0]), -x, y),
            Plane(np.array([0.0, -h, 0.0]), z, y),
            Plane(np.array([0.0, 0.0, d]), x, -z),
            Plane(np.array([0.0, -h, 0.0]), x, z),
        )

    def face_size(self, i: int) -> tuple[float, float]:
        """Width and height (m) of face ``i`` of :attr:`faces`."""
        w, d, h = self.width, self.depth, self.height
        return ((w, h), (d, h), (w, h), (d, h), (w, d), (w, d))[i]

    def painting_corners(self, p: Painting) -> Array:
        """World corners TL, TR, BR, BL of the picture (inside its frame)."""
        face = self.faces[p.wall]
        s = np.array([p.s0, p.s0 + p.width, p.s0 + p.width, p.s0])
        t = np.array([p.t0, p.t0, p.t0 + p.height, p.t0 + p.height])
        return face.point(s, t)


# ---------------------------------------------------------------------------- textures
def _noise(rng: np.random.Generator, shape: tuple[int, int], scales: tuple[float, ...]) -> Array:
    out = np.zeros(shape, np.float32)
    for i, sigma in enumerate(scales):
        n = rng.standard_normal(shape).astype(np.float32)
        n = cv2.GaussianBlur(n, (0, 0), sigma) if sigma > 0 else n
        out += n / (n.std() + 1e-6) / (i + 1)
    return out / (np.abs(out).max() + 1e-6)


def wall_texture(rng: np.random.Generator, w_px: int, h_px: int, base: tuple[int, int, int],
                 density: float) -> Image:
    """Plaster: base colour with blotches, fine grain, a dado rail and a skirting board."""
    n = _noise(rng, (h_px, w_px), (density * 0.4, density * 0.08, 1.0))
    img = np.clip(np.array(base, np.float32) * (1 + 0.12 * n[..., None]), 0, 255)
    rail = int(h_px * 0.68)
    img[rail: rail + max(2, int(0.03 * density))] *= 0.75
    img[int(h_px * 0.96):] = np.array(base, np.float32) * 0.45
    return img.astype(np.uint8)


def floor_texture(rng: np.random.Generator, w_px: int, h_px: int, density: float) -> Image:
    """Parquet: planks 0.15 m wide with grain and per-plank tone."""
    n = _noise(rng, (h_px, w_px), (density * 0.02, 1.0))
    plank = max(2, int(0.15 * density))
    tone = rng.uniform(0.8, 1.15, size=w_px // plank + 1)
    cols = np.arange(w_px) // plank
    base = np.array([60, 95, 140], np.float32)
    img = base * tone[cols][None, :, None] * (1 + 0.15 * n[..., None])
    img[:, (np.arange(w_px) % plank) == 0] *= 0.5
    return np.clip(img, 0, 255).astype(np.uint8)


def ceiling_texture(rng: np.random.Generator, w_px: int, h_px: int, density: float) -> Image:
    """A ceiling's texture: light grey with a faint noise of ``density``."""
    n = _noise(rng, (h_px, w_px), (density * 0.3, 1.0))
    img = np.clip(230 * (1 + 0.03 * n[..., None]) * np.ones(3, np.float32), 0, 255)
    return img.astype(np.uint8)


def person_texture(rng: np.random.Generator, density: float, width: float = 0.55,
                   height: float = 1.75) -> NDArray[np.uint8]:
    """A BGRA figure: head, torso in a patterned coat, legs; transparent around."""
    w, h = max(8, int(width * density)), max(16, int(height * density))
    img = np.zeros((h, w, 4), np.uint8)
    coat = rng.integers(30, 200, size=3).tolist()
    skin = [int(v) for v in rng.integers(90, 200) * np.array([0.75, 0.85, 1.0])]
    cx = w // 2
    cv2.ellipse(img, (cx, int(0.07 * h)), (int(0.16 * w), int(0.065 * h)), 0, 0, 360, skin + [255], -1)
    cv2.rectangle(img, (int(0.1 * w), int(0.14 * h)), (int(0.9 * w), int(0.55 * h)), coat + [255], -1)
    cv2.rectangle(img, (int(0.22 * w), int(0.55 * h)), (int(0.47 * w), h - 1), [40, 40, 50, 255], -1)
    cv2.rectangle(img, (int(0.53 * w), int(0.55 * h)), (int(0.78 * w), h - 1), [40, 40, 50, 255], -1)
    stripes = (_noise(rng, (h, w), (max(1.0, 0.01 * density), 1.0)) * 40).astype(np.int16)
    body = img[..., 3] > 0
    img[..., :3] = np.clip(img[..., :3].astype(np.int16) + stripes[..., None] * body[..., None], 0, 255)
    return img
