"""Undistorted pixels of the raw pixels on lattices over the frame, computed once per tile
and kept, for the dense maps of frame crops and the many points of the occlusion check's
patches."""

from __future__ import annotations

from collections.abc import Callable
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
        self._errors: dict[tuple[int, int], Array] = {}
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
        return self._assembled(self._tile, i0, j0, nx, ny, (2,))

    def at(self, raw: Array, tol_px: float) -> Array:
        """Undistorted pixels (N, 2) of raw pixels ``raw`` (N, 2): bilinear between the
        four nodes around each where that cell's bilinear value at its centre lies within
        ``tol_px`` of exact (a bilinear cell errs most near its centre), exact
        (:meth:`CameraModel.undistorted_from_raw`) elsewhere and off the frame.  Many
        points on a few cells cost a few array operations instead of an iterative
        undistortion each (with a pinhole model's eight coefficients, 1-2 ms per 1000
        points); the lens bends fast near a frame's corners, where cells fail the test.
        Other models are undistorted exactly: a fisheye's closed form costs less than the
        interpolation (0.3 against 0.5 ms per 1000 points)."""
        raw = np.asarray(raw, np.float64).reshape(-1, 2)
        if self.camera.model != "pinhole":
            return self.camera.undistorted_from_raw(raw, self.p)
        out = np.full(raw.shape, np.nan)
        on = np.isfinite(raw).all(axis=1) & (raw >= 0).all(axis=1) & \
            (raw[:, 0] < self.camera.width) & (raw[:, 1] < self.camera.height)
        if on.any():
            q = raw[on] / self.step
            cell = np.floor(q).astype(np.int64)
            (i0, j0), (i1, j1) = cell.min(axis=0), cell.max(axis=0)
            nx, ny = int(i1 - i0) + 1, int(j1 - j0) + 1  # cells; one node more each way
            nodes = self.grid(int(i0), int(j0), nx + 1, ny + 1).reshape(-1, 2)
            errs = self._assembled(self._cell_errors, int(i0), int(j0), nx, ny, ()).ravel()
            a, b = cell[:, 0] - i0, cell[:, 1] - j0
            f = q - cell
            fx, fy = f[:, :1], f[:, 1:]
            k = b * (nx + 1) + a  # the cell's top-left node
            top = nodes[k] + fx * (nodes[k + 1] - nodes[k])
            low = nodes[k + nx + 1] + fx * (nodes[k + nx + 2] - nodes[k + nx + 1])
            out[on] = top + fy * (low - top)
            exact = np.nonzero(on)[0][~(errs[b * nx + a] <= tol_px)]
            on[exact] = False
        if (~on).any():
            out[~on] = self.camera.undistorted_from_raw(raw[~on], self.p)
        return out

    def _assembled(self, tile_of: Callable[[int, int], Array], i0: int, j0: int, nx: int, ny: int,
                   depth: tuple[int, ...]) -> Array:
        """The per-node values ``tile_of`` gives a tile, shape (t, t, *depth), for nodes
        i0 <= i < i0 + nx, j0 <= j < j0 + ny, put together from the tiles they lie on."""
        t = self.tile
        out = np.empty((ny, nx, *depth))
        for tj in range(j0 // t, (j0 + ny - 1) // t + 1):
            c, d = max(tj * t, j0), min(tj * t + t, j0 + ny)
            for ti in range(i0 // t, (i0 + nx - 1) // t + 1):
                a, b = max(ti * t, i0), min(ti * t + t, i0 + nx)
                block = tile_of(ti, tj)
                out[c - j0:d - j0, a - i0:b - i0] = block[c - tj * t:d - tj * t, a - ti * t:b - ti * t]
        return out

    def _cell_errors(self, ti: int, tj: int) -> Array:
        """How far (px, inf where unknown) the bilinear value at the centre of each cell of
        tile (ti, tj) lies from the exact one, shape (t, t); cell (i, j) spans nodes i..i+1,
        j..j+1."""
        errs = self._errors.get((ti, tj))
        if errs is None:
            s, t = self.step, self.tile
            nodes = self.grid(ti * t, tj * t, t + 1, t + 1)
            bilinear = 0.25 * (nodes[:-1, :-1] + nodes[1:, :-1] + nodes[:-1, 1:] + nodes[1:, 1:])
            xx, yy = np.meshgrid(s * (np.arange(ti * t, ti * t + t) + 0.5),
                                 s * (np.arange(tj * t, tj * t + t) + 0.5))
            exact = self.camera.undistorted_from_raw(np.column_stack([xx.ravel(), yy.ravel()]), self.p)
            errs = np.hypot(*(bilinear.reshape(-1, 2) - exact).T).reshape(t, t)
            errs = np.where(np.isfinite(errs), errs, np.inf)
            self._errors[(ti, tj)] = errs
        return errs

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
