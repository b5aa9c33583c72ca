"""The thesis's method: homographies between consecutive frames, chained to a keyframe.

Chapter by chapter (``../shared/seed``):

3.2 Undistortion
    Frames are undistorted with the fisheye model, R = I, balance = 1, new size = image
    size, fov_scale = 1 (``CameraModel.undistorted_camera_matrix``).  The *central
    rectangle* is the largest rectangle centred on the image that holds only real
    pixels, computed from the undistortion maps.  At the thesis's calibration the
    undistortion maps give 1267x493 px where the thesis reports 737x286: both sides are
    0.58 of ours, so the thesis's OpenCV produced a smaller focal length for the same
    parameters.  The thresholds below are the thesis's for 737x286 and are scaled with
    the rectangle's size (x thresholds by width / 737, y by height / 286, movement by the
    mean of both); ``ChainConfig.central_rect`` forces a size.
3.3.2 Enhancement
    Grayscale, unsharp mask (the image plus ``unsharp_amount`` times its difference
    from a Gaussian-blurred copy), CLAHE with clip limit 2.
3.3.3 Keypoints and matrices
    SURF when the installed OpenCV has it (a nonfree build), else SIFT (``run.json``
    says which).  For a pair (a <- b) the keypoints of b's central rectangle (detected on
    the crop, the crop offset added back) are matched with FLANN to the whole of a
    (Lowe's ratio test) and a homography is fitted with RANSAC: ``a_from_b``.
3.4 Error detection and correction (Figure 3.6)
    The central rectangle's corners A, B, C, D (TL, TR, BR, BL) are transformed by the
    candidate ``prev_from_cur`` (T) and by the previously accepted one (T').  The
    formula in the text is partly garbled; the reading that matches the prose is:
    reject when a side is slanted — |Ax - Dx| > 150 or |Bx - Cx| > 150 or
    |Ay - By| > 100 or |Cy - Dy| > 100 —, when opposite sides differ too much in
    length — |Bx - Ax| / |Cx - Dx| or |Dy - Ay| / |Cy - By| outside [2/3, 1.5] —,
    when the corners are out of order — min(Bx, Cx) < max(Ax, Dx) or
    min(Cy, Dy) < max(Ay, By) —, or when the summed corner movement against T',
    sum over the corners of |X - X'| + |Y - Y'|, exceeds the movement threshold.
    The threshold is 20 px, then in a second round 40 px, plus 40 px for every
    consecutive fallback.  A rejected direct result is replaced by composing through
    up to 5 nearby frames on each side (n = k+1, k-2, k+2, k-3, ...):
    ``prev_from_cur = prev_from_n @ n_from_cur``.  If nothing passes either round,
    the previous transform is repeated (a fallback).
3.5 Keyframe and ROI
    Accepted transforms are accumulated; frames before the keyframe are carried to it
    by backtracking once it is reached (``key_from_frame``).  ROIs are AOIs (their
    perspective transform is validated when they are built).
3.6 Gaze
    Each gaze sample is undistorted and carried to the keyframe by its nearest frame's
    transform, then to ROI coordinates (``mapping.engine``).
3.3.3 Cache
    Every pair homography is kept in a CSV (``a, b, inliers, h00..h22``) keyed by the
    video's content and the settings, and reused across keyframes, ROIs and sections;
    ``gazemap precompute`` fills it for a whole video.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._io import atomic_file
from ..camera import CameraModel
from ..errors import CancelledError
from ..geometry import apply

__all__ = ["ChainConfig", "central_rectangle", "enhance", "valid_transform", "ChainTracker",
           "PairCache", "feature_name", "rect_corners"]

Array = NDArray[np.floating]  # float64 mostly; float32 where OpenCV gives it
THESIS_RECT = (737, 286)
KEYFRAME, TRACKED, CORRECTED, REPEATED = 1, 2, 3, 4


@dataclass(frozen=True)
class ChainConfig:
    """The settings of the thesis's chained method (``--method chain``), each with its unit
    and, where it has one, the thesis's value."""
    unsharp_sigma: float = 3.0
    """Gaussian blur of the unsharp mask (px)."""
    unsharp_amount: float = 0.5
    """sharpened = image + amount * (image - blurred)."""
    clahe_clip: float = 2.0
    """CLAHE clip limit (the thesis: 2)."""
    clahe_tile: int = 8
    """CLAHE tiles per side (OpenCV's default)."""
    features: str = "auto"
    """"auto" (SURF if available, else SIFT), "surf" or "sift"."""
    surf_hessian: float = 400.0
    """SURF Hessian threshold."""
    ratio: float = 0.7
    """Lowe's ratio test for FLANN matches."""
    ransac_px: float = 3.0
    """RANSAC reprojection threshold (px)."""
    min_matches: int = 10
    """Fewer good matches give no result."""
    side_x_px: float = 150.0
    """Largest horizontal slant of a vertical side (px at 737 px width)."""
    side_y_px: float = 100.0
    """Largest vertical slant of a horizontal side (px at 286 px height)."""
    side_ratio: float = 1.5
    """Opposite sides may differ in length by this factor (and 1/factor)."""
    movement_px: tuple[float, float] = (20.0, 40.0)
    """Summed corner movement against the previous transform, first and second round
    (px at 737x286)."""
    fallback_px: float = 40.0
    """Added to the movement threshold for every consecutive fallback (px)."""
    nearby: int = 5
    """Nearby frames tried on each side when a result is rejected."""
    central_rect: tuple[int, int] | None = None
    """Force the central rectangle's size (w, h); None: computed from the maps."""

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (for ``run.json`` and the cache key)."""
        return asdict(self)


# ------------------------------------------------------------------- 3.2 undistortion
def central_rectangle(valid: NDArray[np.bool_]) -> tuple[int, int, int, int]:
    """(x, y, w, h) of the largest rectangle centred on the image's middle pixel (so with
    odd sides) that holds only valid pixels."""
    h, w = valid.shape
    cx, cy = (w - 1) // 2, (h - 1) // 2
    row = valid[:, cx]
    half = np.zeros(h, np.int64)
    for y in np.nonzero(row)[0]:
        r = valid[y]
        left = r[: cx + 1][::-1]
        right = r[cx:]
        nl = int(np.argmin(left)) if not left.all() else len(left)
        nr = int(np.argmin(right)) if not right.all() else len(right)
        half[y] = min(nl, nr) - 1
    best = (0, 0, 0)
    for hh in range(0, min(cy, h - 1 - cy) + 1):
        rows = half[cy - hh: cy + hh + 1]
        if not row[cy - hh] or not row[cy + hh]:
            break
        hw = int(rows.min())
        area = (2 * hw + 1) * (2 * hh + 1)
        if area > best[0]:
            best = (area, hw, hh)
    _, hw, hh = best
    return cx - hw, cy - hh, 2 * hw + 1, 2 * hh + 1


def rect_corners(rect: tuple[int, int, int, int]) -> Array:
    """A, B, C, D (TL, TR, BR, BL) of a rectangle (x, y, w, h)."""
    x, y, w, h = rect
    return np.array([[x, y], [x + w - 1, y], [x + w - 1, y + h - 1], [x, y + h - 1]], np.float64)


# ------------------------------------------------------------------- 3.3.2 enhancement
def enhance(gray: NDArray[np.uint8], cfg: ChainConfig, clahe: Any | None = None) -> NDArray[np.uint8]:
    """The thesis's enhancement of a frame before its features are found: an unsharp mask, then
    CLAHE."""
    blur = cv2.GaussianBlur(gray, (0, 0), cfg.unsharp_sigma)
    sharp = cv2.addWeighted(gray, 1.0 + cfg.unsharp_amount, blur, -cfg.unsharp_amount, 0)
    clahe = clahe or cv2.createCLAHE(cfg.clahe_clip, (cfg.clahe_tile, cfg.clahe_tile))
    return clahe.apply(sharp)


# ------------------------------------------------------------------- 3.3.3 keypoints
def _surf(cfg: ChainConfig) -> Any | None:
    try:
        xfeatures2d: Any = cv2.xfeatures2d  # contrib wheels only; SURF in nonfree builds only
        return xfeatures2d.SURF_create(cfg.surf_hessian)
    except (AttributeError, cv2.error):
        return None


def feature_name(cfg: ChainConfig) -> str:
    """The name of the features the settings give: SURF where asked for (or, with ``auto``,
    where the installed OpenCV has it), else SIFT."""
    if cfg.features == "sift":
        return "SIFT"
    surf = _surf(cfg)
    if surf is None and cfg.features == "surf":
        raise ValueError("SURF is not in the installed OpenCV (a nonfree build is needed)")
    return "SURF" if surf is not None else "SIFT"


@dataclass
class _Features:
    full_xy: NDArray[np.float32]
    full_desc: NDArray[np.float32] | None
    crop_xy: NDArray[np.float32]
    crop_desc: NDArray[np.float32] | None


class _Detector:
    def __init__(self, cfg: ChainConfig, rect: tuple[int, int, int, int]):
        self.cfg, self.rect = cfg, rect
        self.name = feature_name(cfg)
        self.det: Any = _surf(cfg) if self.name == "SURF" else cv2.SIFT.create()
        self.matcher = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 5}, {"checks": 50})

    def features(self, img: NDArray[np.uint8]) -> _Features:
        x, y, w, h = self.rect
        kp, desc = self.det.detectAndCompute(img, None)
        ckp, cdesc = self.det.detectAndCompute(np.ascontiguousarray(img[y: y + h, x: x + w]), None)
        full = np.array([k.pt for k in kp], np.float32).reshape(-1, 2)
        crop = np.array([k.pt for k in ckp], np.float32).reshape(-1, 2) + np.array([x, y], np.float32)
        return _Features(full, desc, crop, cdesc)

    def pair(self, a: _Features, b: _Features) -> tuple[Array | None, int]:
        """``a_from_b`` from b's central rectangle matched to all of a."""
        if a.full_desc is None or b.crop_desc is None or len(a.full_desc) < 2 or len(b.crop_desc) < 2:
            return None, 0
        knn = self.matcher.knnMatch(b.crop_desc, a.full_desc, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < self.cfg.ratio * m[1].distance]
        if len(good) < self.cfg.min_matches:
            return None, 0
        src = b.crop_xy[[m.queryIdx for m in good]]
        dst = a.full_xy[[m.trainIdx for m in good]]
        h, mask = cv2.findHomography(src, dst, cv2.RANSAC, self.cfg.ransac_px)
        if h is None or not np.isfinite(h).all():
            return None, 0
        return h.astype(np.float64), int(mask.sum())


# ------------------------------------------------------------------- 3.4 error detection
def _scales(rect: tuple[int, int, int, int]) -> tuple[float, float]:
    return rect[2] / THESIS_RECT[0], rect[3] / THESIS_RECT[1]


def valid_transform(h: Array, prev: Array, rect: tuple[int, int, int, int], movement_px: float,
                    cfg: ChainConfig = ChainConfig()) -> bool:
    """Figure 3.6: is the candidate ``h`` (prev_from_cur) acceptable after ``prev``?"""
    sx, sy = _scales(rect)
    corners = rect_corners(rect)
    t = apply(h, corners)
    if not np.isfinite(t).all():
        return False
    (ax, ay), (bx, by), (cx, cy), (dx, dy) = t
    if abs(ax - dx) > cfg.side_x_px * sx or abs(bx - cx) > cfg.side_x_px * sx:
        return False
    if abs(ay - by) > cfg.side_y_px * sy or abs(cy - dy) > cfg.side_y_px * sy:
        return False
    lo, hi = 1.0 / cfg.side_ratio, cfg.side_ratio
    top, bottom, left, right = abs(bx - ax), abs(cx - dx), abs(dy - ay), abs(cy - by)
    if bottom <= 0 or right <= 0 or not (lo <= top / bottom <= hi and lo <= left / right <= hi):
        return False
    if min(bx, cx) < max(ax, dx) or min(cy, dy) < max(ay, by):
        return False
    moved = float(np.abs(t - apply(prev, corners)).sum())
    return moved <= movement_px * (sx + sy) / 2


# ------------------------------------------------------------------- pair cache (CSV)
class PairCache:
    """Pair homographies ``a_from_b`` in a CSV file (the thesis caches its matrices)."""

    COLUMNS = ["a", "b", "inliers"] + [f"h{i}{j}" for i in range(3) for j in range(3)]

    def __init__(self, path: Path | None):
        self.path = path
        self.pairs: dict[tuple[int, int], tuple[Array | None, int]] = {}
        self.dirty = False
        if path is not None and path.is_file():
            self._load(path)

    def _load(self, path: Path) -> None:
        try:
            with path.open(newline="") as fh:
                for row in csv.DictReader(fh):
                    h = np.array([float(row[c]) for c in self.COLUMNS[3:]]).reshape(3, 3)
                    key = (int(row["a"]), int(row["b"]))
                    self.pairs[key] = (h if np.isfinite(h).all() else None, int(row["inliers"]))
        except (OSError, KeyError, ValueError):
            self.pairs.clear()  # a damaged cache is recomputed, never trusted

    def get(self, a: int, b: int) -> tuple[Array | None, int] | None:
        """The cached transform from frame ``b`` to frame ``a`` with its inliers, or None where
        it was not computed."""
        return self.pairs.get((a, b))

    def put(self, a: int, b: int, h: Array | None, inliers: int) -> None:
        """Keep the transform from frame ``b`` to frame ``a`` (None: none found) with its
        inliers."""
        self.pairs[(a, b)] = (h, inliers)
        self.dirty = True

    def save(self) -> None:
        """Write the pairs to the cache file, through a temporary name, where any were added."""
        if self.path is None or not self.dirty:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(self.path) as tmp, tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.COLUMNS)
            for (a, b), (h, n) in sorted(self.pairs.items()):
                flat = h.ravel() if h is not None else np.full(9, np.nan)
                w.writerow([a, b, n] + [f"{v:.12g}" for v in flat])
        self.dirty = False


# ------------------------------------------------------------------- the chain
@dataclass
class ChainResult:
    prev_from_cur: Array
    """(F, 3, 3): frame k-1 from frame k, for frames first..stop-1 (identity at first)."""
    status: NDArray[np.int8]
    inliers: NDArray[np.int32]


class ChainTracker:
    """Consecutive-frame homographies with the thesis's error detection and correction."""

    def __init__(self, camera: CameraModel, p: Array, cfg: ChainConfig = ChainConfig(),
                 cache: PairCache | None = None):
        self.cfg, self.camera, self.p = cfg, camera, p
        self.maps = camera.undistortion_maps(p)
        valid = cv2.remap(np.full((camera.height, camera.width), 255, np.uint8), *self.maps,
                          cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT) > 0
        rect = central_rectangle(valid)
        if cfg.central_rect is not None:
            w, h = cfg.central_rect
            cx, cy = (camera.width - 1) // 2, (camera.height - 1) // 2
            rect = (cx - w // 2, cy - h // 2, w, h)
        self.rect = rect
        self.detector = _Detector(cfg, rect)
        self.clahe = cv2.createCLAHE(cfg.clahe_clip, (cfg.clahe_tile, cfg.clahe_tile))
        self.cache = cache or PairCache(None)

    def undistort(self, gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Frame ``gray`` in the undistorted pinhole view."""
        return cv2.remap(gray, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def run(self, frames: Iterator[tuple[int, NDArray[np.uint8]]], first: int, stop: int,
            progress: Callable[[int, int], None] | None = None,
            cancel: Callable[[], bool] | None = None) -> ChainResult:
        """Chain frames ``first .. stop - 1`` onto the first one: each frame's transform from
        the one before, composed, with the thesis's fallbacks where a pair fails."""
        n = stop - first
        out = np.tile(np.eye(3), (n, 1, 1))
        status = np.zeros(n, np.int8)
        inliers = np.zeros(n, np.int32)
        window = _Window(frames, self)
        prev: Array = np.eye(3)
        fallbacks = 0
        status[0] = TRACKED
        for k in range(first + 1, stop):
            if cancel is not None and cancel():
                raise CancelledError("cancelled by the user")
            h, how, inl = self._step(k, first, stop, prev, fallbacks, window)
            if h is None:
                h, how, fallbacks = prev, REPEATED, fallbacks + 1
            else:
                fallbacks = 0
            out[k - first], status[k - first], inliers[k - first] = h, how, inl
            prev = h
            window.forget(k - self.cfg.nearby - 1)
            if progress is not None:
                progress(k - first + 1, n)
        return ChainResult(out, status, inliers)

    def _candidates(self, k: int, first: int, stop: int) -> Iterator[int]:
        """Nearby frames n (k+1, k-2, k+2, k-3, ...) within the section."""
        for step in range(1, self.cfg.nearby + 1):
            for n in (k + step, k - 1 - step):
                if first <= n < stop:
                    yield n

    def _step(self, k: int, first: int, stop: int, prev: Array, fallbacks: int,
              window: _Window) -> tuple[Array | None, int, int]:
        tried: list[tuple[Array, int, int]] = []
        direct, n_direct = window.pair(k - 1, k)
        if direct is not None:
            tried.append((direct, TRACKED, n_direct))
        for rnd, base in enumerate(self.cfg.movement_px):
            thr = base + self.cfg.fallback_px * fallbacks
            for h, how, inl in tried:
                if valid_transform(h, prev, self.rect, thr, self.cfg):
                    return h, how, inl
            if rnd == 0:
                for n in self._candidates(k, first, stop):
                    a, na = window.pair(k - 1, n)
                    b, nb = window.pair(n, k)
                    if a is None or b is None:
                        continue
                    h = a @ b
                    tried.append((h, CORRECTED, min(na, nb)))
                    if valid_transform(h, prev, self.rect, thr, self.cfg):
                        return h, CORRECTED, min(na, nb)
        return None, REPEATED, 0


class _Window:
    """Frames around the current one, read ahead on demand; features computed only for
    the frames a pair not in the cache needs."""

    def __init__(self, frames: Iterator[tuple[int, NDArray[np.uint8]]], tracker: ChainTracker):
        self.frames, self.tracker = frames, tracker
        self.images: dict[int, NDArray[np.uint8]] = {}
        self.feats: dict[int, _Features] = {}

    def get(self, j: int) -> _Features:
        if j in self.feats:
            return self.feats[j]
        while j not in self.images:
            index, gray = next(self.frames)
            self.images[index] = gray.copy()
        t = self.tracker
        self.feats[j] = t.detector.features(enhance(t.undistort(self.images[j]), t.cfg, t.clahe))
        return self.feats[j]

    def pair(self, a: int, b: int) -> tuple[Array | None, int]:
        cached = self.tracker.cache.get(a, b)
        if cached is not None:
            return cached
        fa, fb = self.get(a), self.get(b)
        # FLANN's randomized trees and RANSAC draw from OpenCV's random state: seeded by the
        # pair, a pair's matrix is the same in every run, however the run was reached
        cv2.setRNGSeed((a * 1_000_003 + b) % 2**31)
        h, n = self.tracker.detector.pair(fa, fb)
        self.tracker.cache.put(a, b, h, n)
        return h, n

    def forget(self, before: int) -> None:
        for store in (self.images, self.feats):
            for j in [j for j in store if j < before]:
                del store[j]


def cache_path(cache_dir: Path | None, key: str) -> Path | None:
    if cache_dir is None:
        return None
    return Path(cache_dir) / "chain" / f"{key}.csv"
