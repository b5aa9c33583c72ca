"""Undistorted pixels of the raw pixels on lattices over the frame, computed once per tile
and kept, for the dense maps of frame crops."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .camera import CameraModel

__all__ = ["RawLattice"]

Array = NDArray[np.floating]


class RawLattice:
    """Undistorted pixels (the view of camera matrix ``p``) of the raw pixels on the
    lattice of every ``step``-th pixel (nodes at (step * i, step * j)), undistorted once
    per tile of ``tile`` x ``tile`` nodes and kept.  Dense maps of frame crops, taken
    again and again around the same places, read their coarse grids here instead of
    undistorting them afresh (with a pinhole model's eight coefficients that was two
    fifths of a keyframe job's time).  Each node holds what
    :meth:`CameraModel.undistorted_from_raw` gives for it; the whole lattice over a
    1600x1200 frame takes 0.5 MB.  Threads may share one (a tile that two miss at once
    is computed twice, alike)."""

    def __init__(self, camera: CameraModel, p: Array, step: int = 8, tile: int = 16):
        self.camera, self.p, self.step, self.tile = camera, p, step, tile
        self._tiles: dict[tuple[int, int], Array] = {}
        self._border: tuple[Array, Array] | None = None

    def border(self) -> tuple[Array, Array]:
        """The frame's border pixels every ``step`` px (N, 2; the top and bottom rows, then
        the left and right columns) and their rays (N, 3, :meth:`CameraModel.rays_from_raw`),
        computed once."""
        if self._border is None:
            w, hh, s = self.camera.width, self.camera.height, self.step
            xs, ys = np.arange(0, w, s, dtype=np.float64), np.arange(0, hh, s, dtype=np.float64)
            px = np.vstack([np.column_stack([xs, np.zeros_like(xs)]),
                            np.column_stack([xs, np.full_like(xs, hh - 1)]),
                            np.column_stack([np.zeros_like(ys), ys]),
                            np.column_stack([np.full_like(ys, w - 1), ys])])
            self._border = px, self.camera.rays_from_raw(px)
        return self._border

    def grid(self, i0: int, j0: int, nx: int, ny: int) -> Array:
        """Undistorted pixels, shape (ny, nx, 2), of the lattice's nodes (i, j) for
        i0 <= i < i0 + nx, j0 <= j < j0 + ny (any integers), the raw pixels
        (step * i, step * j)."""
        t = self.tile
        out = np.empty((ny, nx, 2))
        for tj in range(j0 // t, (j0 + ny - 1) // t + 1):
            c, d = max(tj * t, j0), min(tj * t + t, j0 + ny)
            for ti in range(i0 // t, (i0 + nx - 1) // t + 1):
                a, b = max(ti * t, i0), min(ti * t + t, i0 + nx)
                block = self._tile(ti, tj)
                out[c - j0:d - j0, a - i0:b - i0] = block[c - tj * t:d - tj * t, a - ti * t:b - ti * t]
        return out

    def _tile(self, ti: int, tj: int) -> Array:
        block = self._tiles.get((ti, tj))
        if block is None:
            s, t = self.step, self.tile
            xx, yy = np.meshgrid(s * np.arange(ti * t, ti * t + t, dtype=np.float64),
                                 s * np.arange(tj * t, tj * t + t, dtype=np.float64))
            pts = np.column_stack([xx.ravel(), yy.ravel()])
            block = self.camera.undistorted_from_raw(pts, self.p).reshape(t, t, 2)
            self._tiles[(ti, tj)] = block
        return block
