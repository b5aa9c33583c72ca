"""Ray casting of a :class:`~gazemap.synth.world.Room` through a real camera model.

Every pixel's viewing ray (from the lens model, so fisheye distortion is exact) is
rotated into the world, intersected with the room's faces, paintings and people, and
coloured from one texture atlas with a single ``cv2.remap``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import sample_points
from ..camera import CameraModel
from .world import Array, Image, Room, ceiling_texture, floor_texture, wall_texture

NONE, PAINTING, PERSON = -1, 10, 100
"""Surface ids: faces are 0..5, painting k is PAINTING + k, person j is PERSON + j."""

_WALL_COLOURS = ((170, 185, 196), (150, 170, 180), (175, 180, 190), (160, 175, 170))


@dataclass(frozen=True)
class Hits:
    """Where rays land: surface id, local coordinates (metres) and distance."""

    surface: NDArray[np.int32]
    s: Array
    t: Array
    depth: Array


@dataclass(frozen=True)
class _Region:
    x0: int
    y0: int
    w: int
    h: int


class Atlas:
    """All textures of a room packed into one image, with their regions."""

    def __init__(self, room: Room, density: float, seed: int):
        rng = np.random.default_rng(seed)
        wall_density = density * 0.5
        images: list[Image] = []
        for i in range(6):
            sw, sh = room.face_size(i)
            w_px, h_px = max(4, int(sw * wall_density)), max(4, int(sh * wall_density))
            if i < 4:
                img = wall_texture(rng, w_px, h_px, _WALL_COLOURS[i], wall_density)
                self._decorate(img, room, i, wall_density, rng)
            elif i == 4:
                img = floor_texture(rng, w_px, h_px, wall_density)
            else:
                img = ceiling_texture(rng, w_px, h_px, wall_density)
            images.append(img)
        for p in room.paintings:
            w_px = max(8, min(p.image.shape[1], int(p.width * density)))
            h_px = max(8, int(round(w_px * p.image.shape[0] / p.image.shape[1])))
            images.append(cv2.resize(p.image, (w_px, h_px), interpolation=cv2.INTER_AREA))
        self.image, self.regions = _pack(images)

    @staticmethod
    def _decorate(img: Image, room: Room, wall: int, density: float,
                  rng: np.random.Generator) -> None:
        """Gilded frames and label plates around the paintings on this wall."""
        for p in room.paintings:
            if p.wall != wall:
                continue
            fw = p.frame_width
            x0, y0 = int((p.s0 - fw) * density), int((p.t0 - fw) * density)
            x1, y1 = int((p.s0 + p.width + fw) * density), int((p.t0 + p.height + fw) * density)
            cv2.rectangle(img, (x0, y0), (x1, y1), (40, 140, 190), -1)
            cv2.rectangle(img, (x0, y0), (x1, y1), (20, 80, 120), max(1, int(0.012 * density)))
            lx, ly = x1 + int(0.08 * density), int((p.t0 + p.height * 0.7) * density)
            lw, lh = int(0.16 * density), int(0.10 * density)
            cv2.rectangle(img, (lx, ly), (lx + lw, ly + lh), (235, 235, 235), -1)
            scale = max(0.2, 0.0012 * density)
            for row in range(3):
                y = ly + int((row + 1) * lh / 4)
                cv2.putText(img, "".join(rng.choice(list("ABCDEFGH1234"), 6)), (lx + 2, y),
                            cv2.FONT_HERSHEY_SIMPLEX, scale * 0.5, (40, 40, 40), 1, cv2.LINE_AA)


def _pack(images: list[Image], pad: int = 4) -> tuple[Image, list[_Region]]:
    width = max(i.shape[1] for i in images) + 2 * pad
    height = sum(i.shape[0] + 2 * pad for i in images)
    atlas = np.zeros((height, width, 3), np.uint8)
    regions, y = [], 0
    for img in images:
        h, w = img.shape[:2]
        padded = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
        atlas[y: y + h + 2 * pad, : w + 2 * pad] = padded
        regions.append(_Region(pad, y + pad, w, h))
        y += h + 2 * pad
    return atlas, regions


def _box_exit(room: Room, origin: Array, dirs: Array) -> tuple[Array, NDArray[np.int32]]:
    """Distance to and index of the face where each ray leaves the room's box."""
    lo = np.array([0.0, -room.height, 0.0], dirs.dtype)
    hi = np.array([room.width, 0.0, room.depth], dirs.dtype)
    o = origin.astype(dirs.dtype)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_axis = np.where(dirs > 0, (hi - o) / dirs, (lo - o) / dirs)
    t_axis[~np.isfinite(t_axis) | (t_axis < 0)] = np.inf
    axis = np.argmin(t_axis, axis=1)
    depth = np.take_along_axis(t_axis, axis[:, None], axis=1)[:, 0]
    positive = np.take_along_axis(dirs, axis[:, None], axis=1)[:, 0] > 0
    # +X east(1) -X west(3); +Y floor(4) -Y ceiling(5); +Z north(0) -Z south(2)
    face = np.array([[3, 1], [5, 4], [2, 0]], np.int32)[axis, positive.astype(int)]
    return depth, face


def trace(room: Room, origin: Array, dirs: Array, time: float, people: bool = True) -> Hits:
    """Intersect world rays (N, 3) from ``origin`` with the room at ``time``."""
    n = len(dirs)
    depth, surface = _box_exit(room, origin, dirs)
    s, tt = np.full(n, np.nan, dirs.dtype), np.full(n, np.nan, dirs.dtype)
    points = origin.astype(dirs.dtype) + dirs * np.where(np.isfinite(depth), depth, 0)[:, None]
    on_face = [np.nonzero(surface == i)[0] for i in range(6)]
    for i, face in enumerate(room.faces):
        idx = on_face[i]
        if idx.size:
            s[idx], tt[idx] = face.local(points[idx])
    for k, p in enumerate(room.paintings):
        idx = on_face[p.wall]
        surface[idx[p.contains(s[idx], tt[idx])]] = PAINTING + k
    hits = Hits(surface, s, tt, depth)
    if people:
        for j in range(len(room.people)):
            trace_person(room, j, origin, dirs, time, np.arange(n), hits)
    return hits


def trace_person(room: Room, j: int, origin: Array, dirs: Array, time: float,
                 idx: NDArray[np.intp], hits: Hits) -> None:
    """Let person ``j`` cover the rays ``idx`` it is in front of (updates ``hits``)."""
    person = room.people[j]
    plane = person.plane(time)
    if plane is None or idx.size == 0:
        return
    d = dirs[idx]
    denom = d @ plane.normal.astype(d.dtype)
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = ((plane.origin - origin) @ plane.normal) / denom
    cand = (dist > 0) & (dist < hits.depth[idx])
    idx, dist = idx[cand], dist[cand]
    ps, pt = plane.local(origin + dirs[idx] * dist[:, None])
    inside = (ps >= 0) & (ps < person.width) & (pt >= 0) & (pt < person.height)
    idx, dist, ps, pt = idx[inside], dist[inside], ps[inside], pt[inside]
    tex = person.texture
    px = np.clip((ps / person.width * tex.shape[1]).astype(int), 0, tex.shape[1] - 1)
    py = np.clip((pt / person.height * tex.shape[0]).astype(int), 0, tex.shape[0] - 1)
    solid = tex[py, px, 3] > 127
    idx = idx[solid]
    hits.depth[idx], hits.surface[idx] = dist[solid], PERSON + j
    hits.s[idx], hits.t[idx] = ps[solid], pt[solid]


class Renderer:
    """Render frames of a room seen by ``camera``; rays are computed once."""

    def __init__(self, room: Room, camera: CameraModel, seed: int = 0):
        self.room, self.camera = room, camera
        h, w = camera.height, camera.width
        ys, xs = np.mgrid[0:h, 0:w]
        rays = camera.rays_from_raw(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64))
        self.valid = np.asarray(np.isfinite(rays).all(axis=1), bool)
        self.rays = np.where(self.valid[:, None], rays, [0.0, 0.0, 1.0]).astype(np.float32)
        theta = np.arccos(np.clip(self.rays[:, 2], -1, 1))
        self.vignette = (1 - 0.35 * (theta / max(theta.max(), 1e-6)) ** 2).reshape(h, w, 1)
        density = max(40.0, camera.camera_matrix[0, 0] / 2.0)
        self.atlas = Atlas(room, density, seed)

    def render(self, position: Array, rotation: Array, time: float) -> tuple[Array, NDArray[np.int32]]:
        """Float BGR image (H, W, 3) in 0..255 and surface ids (H, W) for one pose.

        ``rotation`` is ``world_from_camera`` (3, 3).
        """
        h, w = self.camera.height, self.camera.width
        dirs = self.rays @ rotation.T.astype(np.float32)
        hits = trace(self.room, position, dirs, time, people=False)
        for j in range(len(self.room.people)):
            trace_person(self.room, j, position, dirs, time,
                         self._person_pixels(j, position, rotation, time), hits)
        hits.surface[~self.valid] = NONE
        mx, my = self._atlas_coords(hits)
        img = cv2.remap(self.atlas.image, mx.reshape(h, w), my.reshape(h, w), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT).astype(np.float32)
        flat = img.reshape(-1, 3)
        self._paint_people(hits, flat)
        flat[~self.valid] = 0
        return img * self.vignette, hits.surface.reshape(h, w)

    def _person_pixels(self, j: int, position: Array, rotation: Array,
                       time: float) -> NDArray[np.intp]:
        """Pixels that may show person ``j``: the box around its projected outline."""
        plane = self.room.people[j].plane(time)
        if plane is None:
            return np.zeros(0, np.intp)
        person = self.room.people[j]
        s = np.linspace(0, person.width, 3)
        t = np.linspace(0, person.height, 5)
        ss, tt = np.meshgrid(s, t)
        cam = (plane.point(ss.ravel(), tt.ravel()) - position) @ rotation
        w, h = self.camera.width, self.camera.height
        if np.any(cam[:, 2] < 0.3):  # close or beside the camera: test every pixel
            return np.arange(w * h)
        raw = self.camera.raw_from_rays(cam)
        if not np.isfinite(raw).all():
            return np.arange(w * h)
        pad = 0.05 * w
        x0, y0 = np.maximum(np.floor(raw.min(axis=0) - pad).astype(int), 0)
        x1 = min(int(np.ceil(raw[:, 0].max() + pad)), w - 1)
        y1 = min(int(np.ceil(raw[:, 1].max() + pad)), h - 1)
        if x1 < x0 or y1 < y0:
            return np.zeros(0, np.intp)
        ys, xs = np.mgrid[y0: y1 + 1, x0: x1 + 1]
        return (ys * w + xs).ravel()

    def _atlas_coords(self, hits: Hits) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        mx = np.full(len(hits.surface), -10.0, np.float32)
        my = np.full(len(hits.surface), -10.0, np.float32)
        regions = self.atlas.regions
        for i in range(6):
            m = hits.surface == i
            sw, sh = self.room.face_size(i)
            r = regions[i]
            mx[m] = r.x0 + hits.s[m] / sw * r.w - 0.5
            my[m] = r.y0 + hits.t[m] / sh * r.h - 0.5
        for k, p in enumerate(self.room.paintings):
            m = hits.surface == PAINTING + k
            u, v = p.uv(hits.s[m], hits.t[m])
            r = regions[6 + k]
            mx[m] = r.x0 + u * r.w - 0.5
            my[m] = r.y0 + v * r.h - 0.5
        return mx, my

    def _paint_people(self, hits: Hits, flat: NDArray[np.float32]) -> None:
        for j, person in enumerate(self.room.people):
            m = np.nonzero(hits.surface == PERSON + j)[0]
            if m.size == 0:
                continue
            tex = person.texture
            px = (hits.s[m] / person.width * tex.shape[1] - 0.5).astype(np.float32)
            py = (hits.t[m] / person.height * tex.shape[0] - 0.5).astype(np.float32)
            flat[m] = sample_points(tex[..., :3], px, py).astype(np.float32)


def painting_uv(room: Room, hits: Hits) -> tuple[NDArray[np.int32], Array, Array]:
    """Painting index (-1 if none), u, v for traced hits."""
    idx = np.where((hits.surface >= PAINTING) & (hits.surface < PERSON), hits.surface - PAINTING, -1)
    u, v = np.full(len(idx), np.nan), np.full(len(idx), np.nan)
    for k, p in enumerate(room.paintings):
        m = idx == k
        u[m], v[m] = p.uv(hits.s[m], hits.t[m])
    return idx.astype(np.int32), u, v


