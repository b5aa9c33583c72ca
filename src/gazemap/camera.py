"""Scene-camera models: exact, vectorized distortion and undistortion of points.

Two lens models, both as in OpenCV:

``fisheye``
    Kannala–Brandt, ``theta_d = theta * (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``
    with four coefficients, as in ``cv2.fisheye``.
``pinhole``
    Radial–tangential (Brown–Conrady / rational / thin prism / tilted) with 4, 5, 8,
    12 or 14 coefficients, as in ``cv2.projectPoints``.
``none``
    An ideal pinhole camera; raw pixels are already undistorted.

Pixel coordinates follow OpenCV: pixel centres at integers, origin top-left, an image
spans ``-0.5 .. W - 0.5``.  Names say which space a point lives in: ``raw`` (the scene
video as recorded), ``undistorted`` (a pinhole view with camera matrix ``P``),
``normalized`` (undistorted, ``x/z, y/z``), ``rays`` (unit 3-vectors in the camera frame,
x right, y down, z forward).

Point inverses are solved to machine precision: Newton on ``theta`` for the fisheye
model; for the pinhole model OpenCV's iterative solver refined by Gauss–Newton steps on
the exact forward model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from .errors import FormatError, MissingFileError
from .lens import fisheye_radius, fisheye_theta, fisheye_theta_max, radial_reach

__all__ = ["CameraModel", "THESIS_CAMERA", "load_camera"]

Model = Literal["fisheye", "pinhole", "none"]
Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
_PINHOLE_COUNTS = (4, 5, 8, 12, 14)


def _as_points(points: Any) -> Array:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"expected points of shape (N, 2), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of the scene camera.

    Parameters
    ----------
    model : {"fisheye", "pinhole", "none"}
    width, height : int
        Image size in pixels the intrinsics belong to.
    camera_matrix : ndarray of shape (3, 3)
    dist_coeffs : ndarray of shape (K,)
        4 for fisheye; 4/5/8/12/14 for pinhole; empty for none.
    """

    model: Model
    width: int
    height: int
    camera_matrix: Array = field(repr=False)
    dist_coeffs: Array = field(repr=False)

    def __post_init__(self) -> None:
        k = np.asarray(self.camera_matrix, dtype=np.float64).reshape(3, 3)
        d = np.asarray(self.dist_coeffs, dtype=np.float64).ravel()
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d)
        if self.model not in ("fisheye", "pinhole", "none"):
            raise ValueError(f"unknown camera model {self.model!r}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError("camera width and height must be positive")
        if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError("camera matrix must be finite with positive focal lengths")
        if not np.all(np.isfinite(d)):
            raise ValueError("distortion coefficients must be finite")
        if self.model == "fisheye" and d.size != 4:
            raise ValueError(f"fisheye model needs 4 coefficients, got {d.size}")
        if self.model == "pinhole" and d.size not in _PINHOLE_COUNTS:
            raise ValueError(f"pinhole model needs 4/5/8/12/14 coefficients, got {d.size}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def ideal(cls, width: int, height: int, focal: float | None = None) -> CameraModel:
        """A distortion-free camera (model ``none``) with the principal point centred."""
        f = float(focal if focal is not None else max(width, height))
        k = [[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
        return cls("none", width, height, np.array(k), np.zeros(0))

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same lens for an image resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        k = self.camera_matrix.copy()
        k[0, :] *= sx
        k[1, :] *= sy
        # keep OpenCV's pixel-centre convention: centre c maps to (c + 0.5) * s - 0.5
        k[0, 2] = (self.camera_matrix[0, 2] + 0.5) * sx - 0.5
        k[1, 2] = (self.camera_matrix[1, 2] + 0.5) * sy - 0.5
        return CameraModel(self.model, width, height, k, self.dist_coeffs.copy())

    def to_dict(self) -> dict[str, Any]:
        """The camera as plain values (the layout of a camera JSON file and of ``run.json``)."""
        return {
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """A camera from :meth:`to_dict`'s values."""
        return cls(
            model=data["model"],
            width=int(data["width"]),
            height=int(data["height"]),
            camera_matrix=np.asarray(data.get("camera_matrix"), dtype=np.float64),
            dist_coeffs=np.asarray(data.get("dist_coeffs", []), dtype=np.float64),
        )

    def save(self, path: str | Path) -> None:
        """Write the camera to ``path`` as JSON (:meth:`to_dict`)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    # ------------------------------------------------------------------ rays
    def rays_from_raw(self, points: Any) -> Array:
        """Unit viewing rays, shape (N, 3), for raw pixel points of shape (N, 2)."""
        pts = _as_points(points)
        if self.model == "fisheye":
            return self._fisheye_rays(pts)
        xy = self.normalized_from_raw(pts)
        rays = np.column_stack([xy, np.ones(len(xy))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def raw_from_rays(self, rays: Any) -> Array:
        """Raw pixel points, shape (N, 2), of camera-frame rays of shape (N, 3).

        Fisheye rays may point up to the model's field of view, beyond 90 degrees;
        pinhole rays must have z > 0 (others give NaN).
        """
        r = np.asarray(rays, dtype=np.float64).reshape(-1, 3)
        if self.model == "fisheye":
            return self._fisheye_project(r)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(r[:, 2] > 0, r[:, 2], np.nan)
            xy = r[:, :2] / z[:, None]
        return self.raw_from_normalized(xy)

    # ------------------------------------------------------------------ normalized
    def normalized_from_raw(self, points: Any) -> Array:
        """Undistorted normalized coordinates (x/z, y/z) of raw pixels, shape (N, 2)."""
        pts = _as_points(points)
        if self.model == "fisheye":
            rays = self._fisheye_rays(pts)
            with np.errstate(divide="ignore", invalid="ignore"):
                z = np.where(rays[:, 2] > 1e-12, rays[:, 2], np.nan)
                return rays[:, :2] / z[:, None]
        if self.model == "none":
            return self._pixel_to_plane(pts)
        return self._pinhole_undistort(pts)

    def raw_from_normalized(self, xy: Any) -> Array:
        """Raw pixels of undistorted normalized coordinates, shape (N, 2)."""
        xy = _as_points(xy)
        if self.model == "fisheye":
            rays = np.column_stack([xy, np.ones(len(xy))])
            return self._fisheye_project(rays)
        if self.model == "none":
            return self._plane_to_pixel(xy)
        return self._pinhole_distort(xy)

    # ------------------------------------------------------------------ undistorted px
    def undistorted_camera_matrix(
        self,
        balance: float = 1.0,
        new_size: tuple[int, int] | None = None,
        fov_scale: float = 1.0,
    ) -> Array:
        """Camera matrix ``P`` of the undistorted pinhole view (the thesis: R = I,
        balance = 1, new size = image size, fov_scale = 1)."""
        size = (self.width, self.height)
        new = new_size or size
        k, d = self.camera_matrix, self.dist_coeffs
        if self.model == "fisheye":
            p = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
                k, d.reshape(4, 1), size, np.eye(3), balance=balance, new_size=new,
                fov_scale=fov_scale,
            )
            return np.asarray(p, dtype=np.float64)
        if self.model == "none":
            p = k.copy()
            p[0, :] *= new[0] / size[0]
            p[1, :] *= new[1] / size[1]
            return p
        p, _ = cv2.getOptimalNewCameraMatrix(k, d, size, balance, new)
        p = np.asarray(p, dtype=np.float64)
        p[0, 0] /= fov_scale
        p[1, 1] /= fov_scale
        return p

    def undistorted_from_raw(self, points: Any, p: Array) -> Array:
        """Pixels in the undistorted view with camera matrix ``p`` of raw pixels."""
        xy = self.normalized_from_raw(points)
        return xy @ p[:2, :2].T + p[:2, 2]

    def raw_from_undistorted(self, points: Any, p: Array) -> Array:
        """Raw pixels of pixels in the undistorted view with camera matrix ``p``."""
        pts = _as_points(points)
        xy = np.linalg.solve(p[:2, :2], (pts - p[:2, 2]).T).T
        return self.raw_from_normalized(xy)

    def undistortion_maps(
        self, p: Array, new_size: tuple[int, int] | None = None, fixed_point: bool = True
    ) -> tuple[NDArray[Any], NDArray[Any]]:
        """Maps for ``cv2.remap`` from the raw frame to the undistorted view ``p``.

        ``fixed_point`` gives OpenCV's fast CV_16SC2 maps; otherwise float32 x and y maps.
        """
        size = new_size or (self.width, self.height)
        kind = cv2.CV_16SC2 if fixed_point else cv2.CV_32FC1
        k, d = self.camera_matrix, self.dist_coeffs
        if self.model == "fisheye":
            return cv2.fisheye.initUndistortRectifyMap(
                k, d.reshape(4, 1), np.eye(3), p, size, kind
            )
        return cv2.initUndistortRectifyMap(k, d if d.size else None, np.eye(3), p, size, kind)

    # ------------------------------------------------------------------ internals
    def _pixel_to_plane(self, pts: Array) -> Array:
        """Invert the affine camera matrix: pixel -> distorted normalized plane."""
        k = self.camera_matrix
        y = (pts[:, 1] - k[1, 2]) / k[1, 1]
        x = (pts[:, 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
        return np.column_stack([x, y])

    def _plane_to_pixel(self, xy: Array) -> Array:
        k = self.camera_matrix
        u = k[0, 0] * xy[:, 0] + k[0, 1] * xy[:, 1] + k[0, 2]
        v = k[1, 1] * xy[:, 1] + k[1, 2]
        return np.column_stack([u, v])

    def _theta_d(self, theta: Array) -> tuple[Array, Array]:
        return fisheye_radius(theta, self.dist_coeffs)

    def _fisheye_project(self, rays: Array) -> Array:
        rxy = np.hypot(rays[:, 0], rays[:, 1])
        theta = np.arctan2(rxy, rays[:, 2])
        theta = np.where(theta <= self._fisheye_theta_max(), theta, np.nan)
        theta_d, _ = self._theta_d(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(rxy > 1e-15, theta_d / rxy, 1.0 / np.where(rays[:, 2] > 0, rays[:, 2], np.nan))
        return self._plane_to_pixel(rays[:, :2] * scale[:, None])

    def _fisheye_theta_max(self) -> float:
        """Largest theta up to which theta_d(theta) rises (the lens model's valid range)."""
        return fisheye_theta_max(tuple(self.dist_coeffs.tolist()))

    def _fisheye_rays(self, pts: Array) -> Array:
        dist = self._pixel_to_plane(pts)
        theta_d = np.hypot(dist[:, 0], dist[:, 1])
        theta = fisheye_theta(theta_d, self.dist_coeffs)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(theta_d > 1e-15, np.sin(theta) / theta_d, 1.0)
        return np.column_stack([dist * s[:, None], np.cos(theta)])

    def _pinhole_distort(self, xy: Array) -> Array:
        if len(xy) == 0:
            return np.zeros((0, 2))
        obj = np.column_stack([xy, np.ones(len(xy))]).reshape(-1, 1, 3)
        out, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.camera_matrix,
                                   self.dist_coeffs)
        return out.reshape(-1, 2).astype(np.float64)

    def _pinhole_undistort(self, pts: Array) -> Array:
        if len(pts) == 0:
            return np.zeros((0, 2))
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        xy = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.camera_matrix, self.dist_coeffs,
                                 criteria=crit).reshape(-1, 2).astype(np.float64)
        plain = self._pixel_to_plane(pts)
        worse = self._residual(xy, pts) > self._residual(plain, pts)
        xy[worse] = plain[worse]
        return self._refine(xy, pts)

    def _residual(self, xy: Array, target: Array) -> Array:
        res = np.linalg.norm(self._pinhole_distort(xy) - target, axis=1)
        return np.where(np.isfinite(res), res, np.inf)

    def _refine(self, xy: Array, target: Array, tol: float = 1e-9) -> Array:
        """Damped Gauss-Newton on the exact forward model, backtracking per point.

        Points the model cannot reach (beyond the fold of its radial polynomial, as in
        the extreme corners of some calibrations) come back as NaN.
        """
        xy = xy.copy()
        err = self._residual(xy, target)
        active = np.nonzero(err > tol)[0]
        for _ in range(60):
            if active.size == 0:
                break
            a_xy, a_t, a_err = xy[active], target[active], err[active]
            step = self._solve_step(a_xy, a_t)
            trial, trial_err = a_xy - step, self._residual(a_xy - step, a_t)
            worse = trial_err > a_err
            for _ in range(10):
                if not worse.any():
                    break
                step[worse] *= 0.5
                trial[worse] = a_xy[worse] - step[worse]
                trial_err[worse] = self._residual(trial[worse], a_t[worse])
                worse = trial_err > a_err
            keep = ~worse
            xy[active[keep]] = trial[keep]
            err[active[keep]] = trial_err[keep]
            active = active[keep & (trial_err > tol)]
        r_max = self._pinhole_r_max()
        bad = (err > 1e-6) | (np.hypot(xy[:, 0], xy[:, 1]) > r_max)
        xy[bad] = np.nan
        return xy

    def _pinhole_r_max(self) -> float:
        """Undistorted radius where the radial distortion stops rising (model's range)."""
        return radial_reach(tuple(self.dist_coeffs[:8].tolist()))

    def _solve_step(self, xy: Array, target: Array, eps: float = 1e-7) -> Array:
        f0 = self._pinhole_distort(xy) - target
        fx = (self._pinhole_distort(xy + [eps, 0]) - target - f0) / eps
        fy = (self._pinhole_distort(xy + [0, eps]) - target - f0) / eps
        det = fx[:, 0] * fy[:, 1] - fy[:, 0] * fx[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (fy[:, 1] * f0[:, 0] - fy[:, 0] * f0[:, 1]) / det
            dy = (-fx[:, 1] * f0[:, 0] + fx[:, 0] * f0[:, 1]) / det
        return np.nan_to_num(np.column_stack([dx, dy]))


THESIS_CAMERA = CameraModel(
    model="fisheye",
    width=1280,
    height=720,
    camera_matrix=np.array([[810.54, 0.0, 642.97], [0.0, 811.54, 342.28], [0.0, 0.0, 1.0]]),
    dist_coeffs=np.array([-0.149, -0.048, 0.075, -0.034]),
)
"""The fisheye calibration of the thesis's Pupil Labs scene camera (1280x720)."""


def load_camera(path: str | Path) -> CameraModel:
    """Read a native ``camera.json``; one-line errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError("camera file not found", path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(f"not valid JSON ({exc.__class__.__name__})", path) from None
    if not isinstance(data, dict):
        raise FormatError("expected a JSON object", path)
    missing = [k for k in ("model", "width", "height") if k not in data]
    if data.get("model") != "none" and "camera_matrix" not in data:
        missing.append("camera_matrix")
    if missing:
        raise FormatError(f"missing field(s) {', '.join(missing)}", path)
    if data["model"] == "none" and "camera_matrix" not in data:
        return CameraModel.ideal(int(data["width"]), int(data["height"]))
    try:
        return CameraModel.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise FormatError(str(exc), path) from None
