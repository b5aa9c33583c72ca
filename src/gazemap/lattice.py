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
    """Undistorted pixels (the view of camera matrix ``p``) of raw pixels on lattices of
    every ``step``-th pixel, undistorted once per tile of ``tile`` x ``tile`` nodes and
    kept.  Dense maps of frame crops, taken again and again around the same places, read
    their coarse grids here instead of undistorting them afresh (with a pinhole model's
    eight coefficients that was two fifths of a keyframe job's time).  Each node holds
    what :meth:`CameraModel.undistorted_from_raw` gives for it.  It holds at most
    ``step**2`` lattices over the frame (34 MB at 1600x1200 with step 8).  Threads may
    share one (a tile that two miss at once is computed twice, alike)."""

    def __init__(self, camera: CameraModel, p: Array, step: int = 8, tile: int = 16):
        self.camera, self.p, self.step, self.tile = camera, p, step, tile
        self._tiles: dict[tuple[int, int, int, int], Array] = {}

    def grid(self, x0: int, y0: int, nx: int, ny: int) -> Array:
        """Undistorted pixels, shape (ny, nx, 2), of the raw pixels
        (x0 + step * i, y0 + step * j), i < nx, j < ny (any integers x0, y0)."""
        s, t = self.step, self.tile
        i0, ox = divmod(x0, s)
        j0, oy = divmod(y0, s)
        out = np.empty((ny, nx, 2))
        for tj in range(j0 // t, (j0 + ny - 1) // t + 1):
            c, d = max(tj * t, j0), min(tj * t + t, j0 + ny)
            for ti in range(i0 // t, (i0 + nx - 1) // t + 1):
                a, b = max(ti * t, i0), min(ti * t + t, i0 + nx)
                block = self._tile(ox, oy, ti, tj)
                out[c - j0:d - j0, a - i0:b - i0] = block[c - tj * t:d - tj * t, a - ti * t:b - ti * t]
        return out

    def _tile(self, ox: int, oy: int, ti: int, tj: int) -> Array:
        key = (ox, oy, ti, tj)
        block = self._tiles.get(key)
        if block is None:
            s, t = self.step, self.tile
            xx, yy = np.meshgrid(ox + s * np.arange(ti * t, ti * t + t, dtype=np.float64),
                                 oy + s * np.arange(tj * t, tj * t + t, dtype=np.float64))
            pts = np.column_stack([xx.ravel(), yy.ravel()])
            block = self.camera.undistorted_from_raw(pts, self.p).reshape(t, t, 2)
            self._tiles[key] = block
        return block
