"""Head and eye motion of a viewer in a gallery, with exact poses at any time.

The plan is a list of :class:`Dwell` — attention on one target (a painting, or a spot
with no painting when the viewer turns away) with several fixations on world points.
The head turns to each new target with a minimum-jerk movement (peak speed set per
scene, up to ~300 deg/s), follows the fixations within a dwell only partly, and bobs
while walking.  The eye leads the head by at most ``EYE_LIMIT`` and fixates world
points, so it compensates head motion as a real eye does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it

EYE_LIMIT = np.radians(30.0)
"""Largest eye-in-head angle during a combined eye-head turn (rad); the eye's range
is ~35 deg, real gaze shifts stay a little inside it."""

GRID_DT = 0.001
"""Time step of the sampled head trajectory (s); poses are interpolated between."""


@dataclass
class Fixation:
    """A synthetic fixation: from time ``on`` to ``off`` (s) on a world point (m)."""
    on: float
    off: float
    point: Array  # world point, metres


@dataclass
class Dwell:
    """Attention on one target between ``start`` (head starts turning) and ``end``."""

    target: int | None  # painting index, or None when looking away
    centre: Array  # world point the head aims at
    start: float
    end: float
    turn_speed: float  # peak head speed of the turn to it, rad/s
    fixations: list[Fixation] = field(default_factory=list)


def min_jerk(x: Array) -> Array:
    """The minimum-jerk profile from 0 to 1 of ``x`` (0..1): how a head or an eye moves between
    two places."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x * x)


def yaw_pitch(d: Array) -> tuple[Array, Array]:
    """Yaw (towards +X) and pitch (up) of world directions (N, 3)."""
    return np.arctan2(d[..., 0], d[..., 2]), np.arctan2(-d[..., 1], np.hypot(d[..., 0], d[..., 2]))


def rotation(yaw: Array, pitch: Array, roll: Array) -> Array:
    """world_from_camera rotations (N, 3, 3) = Ry(yaw) Rx(pitch) Rz(roll)."""
    cy, sy, cp, sp, cr, sr = (np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch),
                              np.cos(roll), np.sin(roll))
    n = np.broadcast(yaw, pitch, roll).shape
    ry = np.zeros(n + (3, 3))
    ry[..., 0, 0], ry[..., 0, 2], ry[..., 1, 1], ry[..., 2, 0], ry[..., 2, 2] = cy, sy, 1, -sy, cy
    rx = np.zeros(n + (3, 3))
    rx[..., 0, 0], rx[..., 1, 1], rx[..., 1, 2], rx[..., 2, 1], rx[..., 2, 2] = 1, cp, -sp, sp, cp
    rz = np.zeros(n + (3, 3))
    rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0], rz[..., 1, 1], rz[..., 2, 2] = cr, -sr, sr, cr, 1
    return ry @ rx @ rz


def _wrap(a: Array) -> Array:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _unit(v: Array) -> Array:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass
class Path:
    """Viewer position: waypoints ``(time, x, z)`` joined by minimum-jerk moves."""

    times: Array
    xz: Array
    eye_height: float = 1.6

    def position(self, t: Array) -> Array:
        """The eye's world position (m, N x 3) at times ``t`` (s), walking between the path's
        points with minimum jerk."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        span = self.times[i + 1] - self.times[i]
        w = min_jerk((t - self.times[i]) / np.where(span > 0, span, 1.0))
        xz = self.xz[i] + (self.xz[i + 1] - self.xz[i]) * w[:, None]
        return np.column_stack([xz[:, 0], np.full(len(t), -self.eye_height), xz[:, 1]])


class Trajectory:
    """Exact head pose and eye direction of a plan, at any time."""

    def __init__(self, plan: list[Dwell], path: Path, duration: float, seed: int,
                 follow_gain: float = 0.3):
        self.plan, self.path, self.duration = plan, path, duration
        rng = np.random.default_rng(seed)
        self.grid = np.arange(-0.5, duration + 0.5, GRID_DT)
        base = path.position(self.grid)
        self._speed = np.linalg.norm(np.gradient(base[:, [0, 2]], GRID_DT, axis=0), axis=1)
        self._yaw, self._pitch = self._head_angles(base, follow_gain)
        self._bob(rng)
        self._fix = sorted((f for d in plan for f in d.fixations), key=lambda f: f.on)
        self._fix_on = np.array([f.on for f in self._fix])

    # ------------------------------------------------------------------ head
    def _head_angles(self, pos: Array, gain: float) -> tuple[Array, Array]:
        yaw: Array = np.zeros(len(self.grid))
        pitch: Array = np.zeros(len(self.grid))
        first = True
        for dwell in self.plan:
            for t_c, point, speed in self._head_targets(dwell, gain):
                ty, tp = yaw_pitch(_unit(point - pos))
                if first:
                    yaw, pitch, first = ty.copy(), tp.copy(), False
                    continue
                k = int(np.searchsorted(self.grid, t_c))
                if k >= len(self.grid):
                    continue  # after the end of the recording
                dy, dp = _wrap(ty[k:] - yaw[k:]), tp[k:] - pitch[k:]
                amp = float(np.hypot(dy[0], dp[0]))
                span = max(0.15, 1.875 * amp / speed)
                w = min_jerk((self.grid[k:] - t_c) / span)
                yaw[k:] += dy * w
                pitch[k:] += dp * w
        return yaw, pitch

    @staticmethod
    def _head_targets(dwell: Dwell, gain: float) -> list[tuple[float, Array, float]]:
        out = [(dwell.start, dwell.centre, dwell.turn_speed)]
        for f in dwell.fixations[1:]:
            out.append((f.on, dwell.centre + gain * (f.point - dwell.centre), np.radians(40.0)))
        return out

    def _bob(self, rng: np.random.Generator) -> None:
        g = self.grid
        walking = np.clip(self._speed / 0.5, 0.0, 1.0)
        step = 2 * np.pi * 1.8 * g
        jitter = sum(rng.uniform(0.001, 0.003) * np.sin(2 * np.pi * rng.uniform(0.2, 1.2) * g
                                                        + rng.uniform(0, 6.3)) for _ in range(3))
        self._yaw = self._yaw + jitter
        self._pitch = self._pitch + walking * np.radians(0.6) * np.sin(2 * step) + jitter * 0.7
        self._roll = walking * np.radians(0.9) * np.sin(step) + jitter * 0.5
        self._y_bob = walking * 0.015 * np.sin(2 * step)

    def pose(self, t: Array) -> tuple[Array, Array]:
        """Positions (N, 3) and world_from_camera rotations (N, 3, 3) at times ``t``."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        pos = self.path.position(t)
        pos[:, 1] += np.interp(t, self.grid, self._y_bob)
        yaw = np.interp(t, self.grid, np.unwrap(self._yaw))
        pitch = np.interp(t, self.grid, self._pitch)
        roll = np.interp(t, self.grid, self._roll)
        return pos, rotation(yaw, pitch, roll)

    def angular_speed(self, t: Array) -> Array:
        """Head angular speed (rad/s) at times ``t``."""
        dy = np.gradient(np.unwrap(self._yaw), GRID_DT)
        dp = np.gradient(self._pitch, GRID_DT)
        return np.interp(t, self.grid, np.hypot(dy * np.cos(self._pitch), dp))

    # ------------------------------------------------------------------ eye
    def gaze_world(self, t: Array) -> Array:
        """Unit world gaze directions (N, 3) at times ``t`` (noise-free)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        pos, rot = self.pose(t)
        fwd = rot[:, :, 2]
        out = np.empty((len(t), 3))
        nxt = np.searchsorted(self._fix_on, t, side="right")
        for i, (ti, k) in enumerate(zip(t, nxt, strict=True)):
            out[i] = self._eye_at(ti, int(k), pos[i], fwd[i])
        return out

    def _eye_at(self, t: float, k: int, pos: Array, fwd: Array) -> Array:
        """The eye's world direction; never more than EYE_LIMIT from the head's."""
        return _lead(fwd, self._eye_target(t, k, pos, fwd))

    def _eye_target(self, t: float, k: int, pos: Array, fwd: Array) -> Array:
        prev = self._fix[k - 1] if k > 0 else None
        nxt = self._fix[k] if k < len(self._fix) else None
        if prev is not None and t <= prev.off:
            return _unit(prev.point - pos)
        if prev is None:
            return _unit(nxt.point - pos) if nxt is not None else fwd
        if nxt is None:
            return _unit(prev.point - pos)
        a = _unit(prev.point - pos)
        b = _lead(fwd, _unit(nxt.point - pos))
        gap = nxt.on - prev.off
        sacc = min(gap, 0.06)
        return _slerp(a, b, float(min_jerk(np.array((t - prev.off) / sacc))))


def _lead(fwd: Array, target: Array) -> Array:
    """``target``, or the direction EYE_LIMIT from ``fwd`` towards it if farther."""
    ang = np.arccos(np.clip(fwd @ target, -1, 1))
    if ang <= EYE_LIMIT:
        return target
    return _slerp(fwd, target, EYE_LIMIT / ang)


def _slerp(a: Array, b: Array, w: float) -> Array:
    ang = np.arccos(np.clip(a @ b, -1, 1))
    if ang < 1e-9:
        return a
    return (np.sin((1 - w) * ang) * a + np.sin(w * ang) * b) / np.sin(ang)
