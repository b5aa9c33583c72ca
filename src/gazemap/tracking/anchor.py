"""The default method: every frame registered to each reference itself, so errors
cannot accumulate along a chain.

Per reference and frame:

1. **Track.** Corners anchored on the reference (their reference coordinates fixed
   when they were seeded) are followed with pyramidal Lucas–Kanade flow from the frame
   they were seeded in (forward–backward checked; one flow step from the registration,
   so errors do not add up from frame to frame); their undistorted positions against
   their fixed reference coordinates give ``ref_from_frame`` by MAGSAC.  That homography
   is then re-estimated from the points aligned to the reference itself, warped into the
   frame (``snap``).
2. **Anchor.** Every ``anchor_interval`` frames the reference itself is aligned to the
   frame from the tracked homography (its corners by Lucas-Kanade, then densely by ECC)
   and new corners are seeded from that.  Where that fails, and whenever tracking
   weakens, the frame is registered afresh against the reference's own features
   (RootSIFT, FLANN, ratio test, MAGSAC) in the region where the reference is expected,
   then aligned the same way.  Where both fail (someone in front of part of the picture,
   often in a turn that smears it), the blocks of it left in view carry it where enough
   of them agree on one move (:mod:`~gazemap.tracking.blocks`), and failing that it stays
   located on its tracked points while at least ``min_kept`` hold.
3. **Search.** A reference that is not located is searched for in the whole frame with
   ORB, around the gaze point with SIFT and, when it was lost while followed, with SIFT
   where it was, so one that leaves view or is hidden and comes back is found again.  A
   search is repeated only when the view has moved since the last one (sparse flow at
   quarter resolution measures it) or after ``search_max_interval`` frames: a still view
   that showed nothing shows nothing new.

Every homography is validated: inlier count and share, a convex, unmirrored, not too
small or oblique outline, the reference in front of the camera.  Keypoints are
detected on the raw frame and their coordinates undistorted (no frame is remapped).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .._imaging import in_mask
from .._imaging import inside as in_image
from ..camera import CameraModel, RawLattice
from ..references import Reference
from .blocks import agreeing, block_shifts
from .config import TrackerConfig
from .features import Features, OrbIndex, ReferenceIndex, bit_signs, detect, detect_orb
from .flow import followed
from .homography import Estimate, apply, estimate, plausible
from .turn import turn_between

__all__ = ["LOST", "REGISTERED", "TRACKED", "ChunkResult", "AnchorTracker", "prepare_reference"]

Array = NDArray[np.floating]  # float32 or float64
LOST, REGISTERED, TRACKED = 0, 1, 2


@dataclass
class PreparedReference:
    reference: Reference
    index: ReferenceIndex
    orb: OrbIndex
    outline: Array  # (K, 2) points along the region's border, reference px
    pyramid: list[NDArray[np.uint8]]  # grey reference at halving resolutions
    region: Array  # (4, 2) corners TL TR BR BL of the part that matters: the mask's box


def prepare_reference(ref: Reference, config: TrackerConfig) -> PreparedReference:
    """Features of a reference, computed once (reduced when it is very large).  OpenCV's
    random state is seeded first so that the randomized index is the same in every run."""
    cv2.setRNGSeed(0)
    gray = ref.gray
    scale = min(1.0, config.reference_max_side / max(gray.shape))
    feats = detect(gray, config.reference_features, ref.mask, scale, config.sift_contrast)
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale < 1 else gray
    mask = None
    if ref.mask is not None:
        mask = cv2.resize(ref.mask, small.shape[::-1], interpolation=cv2.INTER_NEAREST)
    orb_pts, orb_desc = detect_orb(small, config.orb_reference_features, mask)
    orb = OrbIndex((orb_pts + 0.5) / scale - 0.5, orb_desc)
    region = ref.region
    (x0, y0), (x1, _), (_, y1) = region[0], region[1], region[2]
    t = np.linspace(0, 1, 9)[:-1]
    top = np.column_stack([x0 + t * (x1 - x0), np.full(8, y0)])
    right = np.column_stack([np.full(8, x1), y0 + t * (y1 - y0)])
    bottom = np.column_stack([x1 - t * (x1 - x0), np.full(8, y1)])
    left = np.column_stack([np.full(8, x0), y1 - t * (y1 - y0)])
    pyramid = [gray]
    while min(pyramid[-1].shape) >= 32 and len(pyramid) < 6:
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    return PreparedReference(ref, ReferenceIndex(feats), orb, np.vstack([top, right, bottom, left]),
                             pyramid, region)


def _extrapolate(later: list[Array]) -> Array | None:
    """``ref_from_frame`` one frame before ``later[0]``, moving as from later[1] to later[0]."""
    if len(later) < 2:
        return later[0] if later else None
    h0, h1 = later[0], later[1]
    try:
        step = np.linalg.inv(h1) @ h0  # frame j+1 -> frame j+2, taken as frame j -> j+1
    except np.linalg.LinAlgError:
        return None
    h = h0 @ step
    return h / h[2, 2]


def _translation(v: Array) -> Array:
    """The 2 x 3 affine map moving by ``v`` (px)."""
    return np.array([[1.0, 0.0, v[0]], [0.0, 1.0, v[1]]])


def _line_kernel(v: Array) -> NDArray[np.float32]:
    """A normalized kernel averaging along the segment ``v`` (px), centred."""
    n = int(np.ceil(np.hypot(*v))) | 1
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    for t in np.linspace(-0.5, 0.5, 2 * n):
        x, y = c + t * v[0], c + t * v[1]
        k[int(round(y)), int(round(x))] += 1.0
    return k / k.sum()


def _match_levels(img: NDArray[np.uint8], like: NDArray[np.uint8],
                  sel: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """``img`` with the mean and spread of ``like`` over ``sel`` (exposure differences)."""
    a = img[sel].astype(np.float32)
    b = like[sel].astype(np.float32)
    gain = b.std() / max(float(a.std()), 1e-3)
    out = (img.astype(np.float32) - a.mean()) * gain + b.mean()
    return np.clip(out, 0, 255).astype(np.uint8)


def _smeared(warped: NDArray[np.uint8], inside: NDArray[np.uint8],
             blur: Array | None) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The warped reference smeared along ``blur`` (px, a vector) as motion smears the
    frame, and its mask less the edge the smear reaches; unchanged under 2 px."""
    if blur is None or np.hypot(*blur) < 2.0:
        return warped, inside
    warped = cv2.filter2D(warped, -1, _line_kernel(blur))
    inside = cv2.erode(inside, np.ones((3, 3), np.uint8), iterations=int(np.hypot(*blur) // 2))
    return warped, inside


def _from_corners(src: Array, dst: Array) -> Array:
    """The homography taking four points ``src`` to ``dst``, normalized."""
    h = cv2.getPerspectiveTransform(np.asarray(src, np.float32), np.asarray(dst, np.float32))
    return h / h[2, 2]


def _box_around(xy: Array, half: float, width: int, height: int) -> tuple[int, int, int, int] | None:
    """The box of ``half`` px each side of ``xy`` within a width x height frame
    (x0, y0, x1, y1), or None where less than 32 px of it is left either way."""
    x0, y0 = int(max(0, xy[0] - half)), int(max(0, xy[1] - half))
    x1, y1 = int(min(width, xy[0] + half)), int(min(height, xy[1] + half))
    return None if x1 - x0 < 32 or y1 - y0 < 32 else (x0, y0, x1, y1)


def _correlation(a: NDArray[np.uint8], b: NDArray[np.uint8], xs: NDArray[np.intp], ys: NDArray[np.intp],
                 dx: int, dy: int) -> float:
    """Normalized correlation of ``a`` at pixels (xs, ys) with ``b`` at (xs + dx, ys + dy)."""
    x2, y2 = xs + dx, ys + dy
    ok = (x2 >= 0) & (x2 < b.shape[1]) & (y2 >= 0) & (y2 < b.shape[0])
    u = a[ys[ok], xs[ok]].astype(np.float64)
    v = b[y2[ok], x2[ok]].astype(np.float64)
    u, v = u - u.mean(), v - v.mean()
    return float((u * v).sum() / max(np.sqrt((u * u).sum() * (v * v).sum()), 1e-9))


def _highpass(img: NDArray[np.uint8], sigma: float) -> NDArray[np.uint8]:
    """``img`` less its Gaussian blur of ``sigma`` px, around grey 128: fine detail without
    the shading."""
    return cv2.addWeighted(img, 1.0, cv2.GaussianBlur(img, (0, 0), sigma), -1.0, 128)


def _work_scale(shape: tuple[int, ...], max_px: int) -> float:
    """The factor (<= 1) that brings an image of ``shape`` to at most ``max_px`` pixels."""
    area = float(shape[0] * shape[1])
    return 1.0 if area <= max_px else float(np.sqrt(max_px / area))


def _reduced(images: tuple[NDArray[Any], ...], inside: NDArray[np.uint8], scale: float
             ) -> tuple[tuple[NDArray[Any], ...], tuple[NDArray[np.uint8], Array] | None]:
    """``images`` and their mask ``inside`` reduced by ``scale`` (area averaging; the mask
    kept where wholly inside), with ``small_from_crop``, the homography from the crop's
    pixels to the reduced ones (pixel centres at integers); the images as they were and
    None where ``scale`` is 1."""
    if scale >= 1.0:
        return images, None
    hh, ww = inside.shape
    size = (max(1, round(ww * scale)), max(1, round(hh * scale)))
    sx, sy = size[0] / ww, size[1] / hh
    small = tuple(cv2.resize(img, size, interpolation=cv2.INTER_AREA) for img in images)
    mask = (cv2.resize(inside, size, interpolation=cv2.INTER_AREA) >= 255).astype(np.uint8) * 255
    small_from_crop = np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1]])
    return small, (mask, small_from_crop)


def _flattened(img: NDArray[np.uint8], sigma: float) -> NDArray[np.float32]:
    """``img`` over its Gaussian blur of ``sigma`` px: the shading of a lens's vignetting
    (a gain that changes slowly across the view) divided out."""
    f = img.astype(np.float32)
    return f / np.maximum(cv2.GaussianBlur(f, (0, 0), sigma), 1.0)


def _ref_coords(mx: NDArray[np.float32], my: NDArray[np.float32],
                pts: NDArray[np.floating]) -> NDArray[np.float32]:
    """Reference coordinates at crop points ``pts`` (N, 2) from the per-pixel maps."""
    x, y = pts[:, 0:1].astype(np.float32), pts[:, 1:2].astype(np.float32)
    return np.column_stack([cv2.remap(mx, x, y, cv2.INTER_LINEAR).ravel(),
                            cv2.remap(my, x, y, cv2.INTER_LINEAR).ravel()])


# the reference warped into a frame (AnchorTracker._warp_reference): the crop's origin
# (x0, y0), the crop, the warped image, the mask of the reference, its coordinates (x, y)
_View = tuple[tuple[int, int], NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8],
              NDArray[np.float32], NDArray[np.float32]]


class MotionGate:
    """How far the view has moved (median sparse flow at quarter resolution, summed) and
    how sharp the frame is (variance of the Laplacian), to tell when a search is worth
    repeating."""

    def __init__(self, width: int, height: int, grid: int = 8):
        self.total = 0.0
        self.step = np.zeros(2)  # the view's motion since the previous frame (px, a vector)
        self.sharpness = 0.0
        self.small: NDArray[np.uint8] | None = None
        self._size = (max(16, width // 4), max(16, height // 4))
        xs = np.linspace(0.1, 0.9, grid) * self._size[0]
        ys = np.linspace(0.1, 0.9, grid) * self._size[1]
        self._pts = np.array([[x, y] for y in ys for x in xs], np.float32).reshape(-1, 1, 2)
        self._prev: NDArray[np.uint8] | None = None
        self._jump = 0.05 * width

    def changed(self, since: NDArray[np.uint8] | None, level: float) -> bool:
        """Whether the view differs from ``since`` by more than ``level`` grey levels."""
        if since is None or self.small is None:
            return True
        return float(cv2.absdiff(self.small, since).mean()) > level

    def update(self, gray: NDArray[np.uint8]) -> None:
        small = gray
        while small.shape[1] >= 2 * self._size[0] and small.shape[0] >= 2 * self._size[1]:
            small = cv2.resize(small, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        if small.shape[::-1] != self._size:  # halving is OpenCV's fast path: ~7x cheaper
            small = cv2.resize(small, self._size, interpolation=cv2.INTER_AREA)
        self.sharpness = float(cv2.Laplacian(small, cv2.CV_32F).var())
        self.small = small
        if self._prev is not None:
            nxt, ok, _ = cv2.calcOpticalFlowPyrLK(self._prev, small, self._pts, None,
                                                  winSize=(15, 15), maxLevel=3)
            ok = ok.ravel().astype(bool)
            if ok.sum() >= 10:
                v = (nxt - self._pts).reshape(-1, 2)[ok]
                self.total += float(np.median(np.linalg.norm(v, axis=1))) * 4.0
                self.step = np.median(v, axis=0) * 4.0
            else:
                self.total += self._jump
                self.step = np.zeros(2)
        self._prev = small


@dataclass
class _State:
    h: Array | None = None  # ref_from_undistorted
    raw: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 1, 2), np.float32))
    ref: Array = field(default_factory=lambda: np.zeros((0, 2)))
    velocity: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 1, 2), np.float32))
    origin: NDArray[np.float32] | None = None  # the points in the frame they were seeded in
    origin_gray: NDArray[np.uint8] | None = None  # that frame
    since_anchor: int = 0
    since_search: int = 10**9
    motion_at_search: float = -1e18
    sharpness_at_search: float = 0.0
    since_window: int = 10**9
    motion_at_window: float = -1e18
    view_at_search: NDArray[np.uint8] | None = None
    view_at_window: NDArray[np.uint8] | None = None
    coasted: int = 0  # frames followed by blocks (:meth:`AnchorTracker._coast`) since the last alignment
    lost_h: Array | None = None  # h where it was last followed, when that was lost
    motion_at_loss: float = 0.0  # MotionGate.total then
    predicted: Array | None = None  # this frame's h from its tracked points, before any registration

    def saved(self) -> tuple[Array | None, NDArray[np.float32], Array, NDArray[np.float32]]:
        """The homography and tracked points, to put back with :meth:`restore`."""
        return self.h, self.raw, self.ref, self.velocity

    def restore(self, saved: tuple[Array | None, NDArray[np.float32], Array, NDArray[np.float32]]) -> None:
        self.h, self.raw, self.ref, self.velocity = saved


@dataclass
class _Flow:
    """Tracked points followed from the warped reference into the frame crop at ``origin``
    (frame px): where they start and end (crop px), which held (found, within
    ``fb_max_px``), the mask of the picture in the crop and its reference coordinates."""

    origin: Array
    start: NDArray[np.float32]
    end: NDArray[np.float32]
    held: NDArray[np.bool_]
    inside: NDArray[np.uint8]
    mx: NDArray[np.float32]
    my: NDArray[np.float32]


@dataclass
class ChunkResult:
    """Per reference: ``ref_from_undistorted`` (F, 3, 3; NaN where not located),
    status (F,) and inlier counts (F,) for frames ``start .. start + F - 1``."""

    start: int
    homographies: dict[str, Array]
    status: dict[str, NDArray[np.int8]]
    inliers: dict[str, NDArray[np.int32]]


FrameHook = Callable[[int, NDArray[np.uint8], dict[str, Array | None], Array], None]
"""Called with each frame processed or filled in: its index, the frame, each reference's
``ref_from_undistorted`` there (None where not located) and the view's motion into it
(px, a vector)."""
GazeAt = Callable[[int], Array | None]


class _Searches:
    """Search features of one frame, computed at most once and only when needed."""

    def __init__(self, tracker: AnchorTracker, gray: NDArray[np.uint8], gaze: Array | None):
        self._t, self._gray, self._gaze = tracker, gray, gaze
        self._orb: tuple[Array, NDArray[np.float32]] | None = None
        self._window: Features | None = None

    @property
    def gaze(self) -> Array | None:
        return self._gaze

    def orb(self) -> tuple[Array, NDArray[np.float32]]:
        """The frame's ORB keypoints and their descriptors as :func:`bit_signs`."""
        if self._orb is None:
            # at the size of a 1280 px wide view, whatever the video's: bounded work a frame
            scale = min(1.0, 1.0 / self._t._px)
            img = self._gray if scale == 1.0 else cv2.resize(self._gray, None, fx=scale, fy=scale,
                                                             interpolation=cv2.INTER_AREA)
            pts, desc = detect_orb(img, self._t.cfg.orb_features)
            if scale != 1.0:
                back = [self._gray.shape[1] / img.shape[1], self._gray.shape[0] / img.shape[0]]
                pts = (pts + 0.5) * back - 0.5
            self._orb = pts, bit_signs(desc)
        return self._orb

    def window(self) -> Features | None:
        if self._gaze is None:
            return None
        if self._window is None:
            cam = self._t.camera
            box = _box_around(self._gaze, 0.5 * self._t.cfg.gaze_window * cam.width, cam.width,
                              cam.height)
            if box is None:
                return None
            x0, y0, x1, y1 = box
            # the window's side grows with the view's width: detected at a 1280 px view's size
            f = detect(self._gray[y0:y1, x0:x1], self._t.cfg.frame_features, None,
                       min(1.0, 1.0 / self._t._px), self._t.cfg.sift_contrast)
            self._window = Features(f.points + [x0, y0], f.descriptors)
        return self._window


class AnchorTracker:
    """Registers frames to references; one instance per recording."""

    def __init__(self, camera: CameraModel, p: Array, references: list[PreparedReference],
                 config: TrackerConfig = TrackerConfig(), lattice: RawLattice | None = None):
        self.camera, self.p, self.refs, self.cfg = camera, p, references, config
        # undistorted raw pixels for the dense maps of crops; a job's trackers share one
        self.lattice = lattice if lattice is not None else RawLattice(camera, p)
        self._px = camera.width / 1280.0  # thresholds are given at 1280 px width
        # the chunk's last frames: undistorted gaze, and the view's motion into each (px)
        self.gaze_history: deque[Array | None] = deque(maxlen=config.backfill_frames + 1)
        self.view_motion: deque[Array] = deque(maxlen=config.backfill_frames + 1)
        # the camera's turn from frame j + 1 into frame j of the chunk, by j: every
        # reference followed back through those frames takes the same
        self.turns: dict[int, Array | None] = {}

    # ------------------------------------------------------------------ public
    def run_chunk(self, frames: Iterable[tuple[int, NDArray[np.uint8]]], start: int, count: int,
                  on_frame: FrameHook | None = None, gaze_at: GazeAt | None = None,
                  core: int | None = None) -> ChunkResult:
        """Process ``count`` consecutive frames starting with a fresh search.

        With ``core``, frames from ``core`` on are a look-ahead: processing stops there
        unless a reference is lost at frame ``core - 1``, and once every such reference
        has been found again (and followed back).  OpenCV's random state is seeded with
        the frame's number before each reference's step, so that a reference's results
        depend neither on how the chunk is reached (cache, cluster worker, another run)
        nor on the other references."""
        names = [r.reference.name for r in self.refs]
        hs = {n: np.full((count, 3, 3), np.nan) for n in names}
        st = {n: np.zeros(count, np.int8) for n in names}
        inl = {n: np.zeros(count, np.int32) for n in names}
        states = {n: _State() for n in names}
        self.gate = MotionGate(self.camera.width, self.camera.height)
        history: deque[NDArray[np.uint8]] = deque(maxlen=self.cfg.backfill_frames + 1)
        self.gaze_history.clear()
        self.view_motion.clear()
        self.turns.clear()
        prev = None
        for index, frame in frames:
            k = index - start
            if core is not None and k >= core:
                missing = [n for n in names if st[n][core - 1] == LOST and not st[n][core - 1:k].any()]
                if not missing:
                    break
            gray = np.ascontiguousarray(frame)
            history.append(gray)
            self.gate.update(gray)
            self.view_motion.append(self.gate.step.copy())
            gaze = gaze_at(index) if gaze_at is not None else None
            self.gaze_history.append(None if gaze is None else
                                     self.camera.undistorted_from_raw(gaze[None], self.p)[0])
            search = _Searches(self, gray, gaze)
            for ref in self.refs:
                n = ref.reference.name
                cv2.setRNGSeed(index)
                status, count_in = self._step(ref, states[n], gray, prev, search)
                st[n][k], inl[n][k] = status, count_in
                if states[n].h is not None and status != LOST:
                    hs[n][k] = states[n].h
                filled: list[int] = []
                if status == REGISTERED and k > 0 and st[n][k - 1] == LOST:
                    filled = self._backfill(ref, states[n], k, history, hs[n], st[n], inl[n])
                elif status == REGISTERED and k > 0 and st[n][k - 1] == TRACKED and self.cfg.settle_back:
                    filled = self._settle_back(ref, states[n], k, history, hs[n], st[n])
                if on_frame is not None:
                    for j in filled:  # let the caller see the frames now located or moved
                        on_frame(start + j, history[j - k - 1], {n: hs[n][j]}, self.view_motion[j - k - 1])
            prev = gray
            if on_frame is not None:
                on_frame(index, gray, {n: (hs[n][k] if st[n][k] else None) for n in names},
                         self.view_motion[-1])
        return ChunkResult(start, hs, st, inl)

    def _backfill(self, ref: PreparedReference, s: _State, k: int,
                  history: deque[NDArray[np.uint8]], hs: Array, st: NDArray[np.int8],
                  inl: NDArray[np.int32]) -> list[int]:
        """Locate a newly found reference backwards through the frames where it was
        missed (motion blur while the head turned onto it, typically); returns them.

        Each earlier frame is tracked from the later one; where the blur defeats that,
        the reference is aligned directly, from the homography extrapolated at the
        motion of the two later frames."""
        back = _State(s.h, s.raw.copy(), s.ref.copy(), np.zeros_like(s.raw))
        frames = list(history)
        filled: list[int] = []
        later: list[Array] = [s.h] if s.h is not None else []
        for step in range(1, len(frames)):
            j = k - step
            if j < 0 or st[j] != LOST or not later:
                break
            before = back.saved()
            count = self._track(back, frames[-step], frames[-step - 1], ref) if len(back.raw) else 0
            turned = self._turned_back(ref, back, step, frames, later[0], j, before, count,
                                       self.cfg.turn_min_motion)
            if turned is None and count < self.cfg.min_tracked:
                tracked = back.saved()
                if self._realign(ref, back, frames[-step - 1], later, step):
                    count = len(back.raw)
                elif (self.cfg.coast and len(self.view_motion) > step  # motion from this frame to the next
                      and self._coast(ref, back, frames[-step - 1], tracked[0] if count >= self.cfg.min_kept
                                      else None, later[0], -self.view_motion[-step])):
                    count = len(back.raw)
                elif count >= self.cfg.min_kept:  # partly hidden (a person in front): follow on
                    back.restore(tracked)
                else:  # nothing else holds: the turn, in slower views too
                    turned = self._turned_back(ref, back, step, frames, later[0], j, before, 0,
                                               self.cfg.turn_fallback_motion) or False
            if turned is False:
                break
            if turned:
                count = len(back.raw)
            assert back.h is not None
            hs[j], st[j], inl[j] = back.h, TRACKED, count
            later.insert(0, back.h)
            filled.append(j)
        return filled

    def _turned_back(self, ref: PreparedReference, back: _State, step: int,
                     frames: list[NDArray[np.uint8]], h_next: Array, j: int,
                     before: tuple[Array | None, NDArray[np.float32], Array, NDArray[np.float32]],
                     count: int, least: float) -> bool | None:
        """Where the view turned into frame ``j`` of the chunk, ``step`` frames before the
        newest, by ``least`` of its width or more, and tracking the reference's own points
        into it (``count`` of them held; ``before``: the state before) failed or put it
        more than ``turn_agree_px`` off where the camera's turn from the frame after it
        puts it (:func:`~gazemap.tracking.turn.turn_between`), place it by that turn and
        put its points there: True, or False where fewer than ``min_kept`` of them are
        then in view (the turn brought the reference into view there: following back
        ends); None (tracking stands) otherwise.  In a smear the reference's own points
        are too few or too soft for the eight parameters of a homography; the whole
        view's turn has three (seed-4 fast: p95 0.95 -> 0.49 % of the width).  But a turn
        is not a step, and the points that give it may be people walking past: where
        tracking holds and agrees it stands, as it also follows the head's step between
        frames (on the one-way walk, frames placed by the turn alone along 10 frames of a
        walking turn drifted 0.2 % of the width a frame)."""
        cfg = self.cfg
        if len(self.view_motion) <= step:
            return None
        motion = self.view_motion[-step]  # from this frame to the next
        if np.hypot(*motion) < least * self.camera.width:
            return None
        if j not in self.turns:
            self.turns[j] = turn_between(self.camera, self.p, frames[-step], frames[-step - 1], -motion,
                                         cfg, self._px)
        turn = self.turns[j]
        if turn is None:
            return None
        h = h_next @ np.linalg.inv(turn)
        h /= h[2, 2]
        if count >= cfg.min_tracked and back.h is not None and \
                self._disagreement(ref, back.h, h) <= cfg.turn_agree_px:
            return None  # tracking held and agrees: it sees the step of the head, too
        back.restore(before)
        back.h = h
        raw = self._raw_of(back.h, back.ref)
        seen = in_image(raw, (self.camera.width, self.camera.height))
        back.raw = raw[seen].astype(np.float32).reshape(-1, 1, 2)
        back.ref, back.velocity = back.ref[seen], np.zeros_like(back.raw)
        back.origin = back.origin_gray = None  # placed in this frame: followed on from it
        return len(back.raw) >= cfg.min_kept

    def _settle_back(self, ref: PreparedReference, s: _State, k: int, history: deque[NDArray[np.uint8]],
                     hs: Array, st: NDArray[np.int8]) -> list[int]:
        """Where the registration of frame ``k`` may find the reference off where its
        tracked points put it (they did by ``settle_min_px`` or more, or were lost) after
        the view moved ``settle_min_motion`` or more in a frame, follow it back from there
        through the frames tracked since the previous registration, and put each between
        its two estimates, the one followed back weighing ``d_fwd² / (d_fwd² + d_back²)``
        (d: frames from each registration): points followed from a registration through a
        smear slide on the picture a little more with each frame (seed-5 fast's retina 1.3
        -> 6.4 % of its width over six frames of a slowing turn, put right at once by the
        next registration), and those followed back from this one are the better the
        nearer it.  Where following back fails part of the way, the frames before are slid
        on the reference by their share of the correction where it stopped; where it
        agrees with the frame's estimate at once, nothing is moved.  Returns the frames
        moved."""
        cfg = self.cfg
        a = k - 1
        while a >= 0 and st[a] == TRACKED and k - a <= cfg.backfill_frames:
            a -= 1
        if s.h is None or a < 0 or st[a] != REGISTERED or a == k - 1:
            return []
        motion = list(self.view_motion)[-(k - a):]
        if max((np.hypot(*m) for m in motion), default=0.0) < cfg.settle_min_motion * self.camera.width:
            return []
        if s.predicted is not None and self._disagreement(ref, s.predicted, s.h) < cfg.settle_min_px:
            return []
        back = _State(s.h, s.raw.copy(), s.ref.copy(), np.zeros_like(s.raw), s.raw.copy(), history[-1])
        moved: list[int] = []
        for j in range(k - 1, a, -1):
            if len(back.raw) < cfg.min_kept or self._track(back, history[j - k], history[j - k - 1],
                                                           ref) < cfg.min_kept:
                break
            assert back.h is not None
            if j == k - 1 and self._disagreement(ref, hs[j], back.h) < cfg.settle_min_px:
                break
            share = (j - a) ** 2 / ((j - a) ** 2 + (k - j) ** 2)
            here = (1 - share) * self._region_seen(ref, hs[j]) + share * self._region_seen(ref, back.h)
            before, hs[j] = hs[j].copy(), _from_corners(here, ref.region)
            moved.append(j)
        if moved and moved[-1] > a + 1:  # followed back part of the way: slide the rest alike
            m = moved[-1]
            slid = apply(hs[m] @ np.linalg.inv(before), ref.region)
            for j in range(a + 1, m):
                share = (j - a) / (m - a)
                h = _from_corners(ref.region, (1 - share) * ref.region + share * slid) @ hs[j]
                hs[j] = h / h[2, 2]
                moved.append(j)
        return moved

    def _disagreement(self, ref: PreparedReference, h: Array, other: Array) -> float:
        """How far apart two homographies put the reference's corners in the frame
        (undistorted px at 1280)."""
        return float(np.abs(self._region_seen(ref, h) - self._region_seen(ref, other)).max()) / self._px

    @staticmethod
    def _region_seen(ref: PreparedReference, h: Array) -> Array:
        """Where ``h`` (``ref_from_undistorted``) puts the corners of the reference's region
        in the frame (undistorted px)."""
        return apply(np.linalg.inv(h), ref.region)

    def follow_on(self, ref: PreparedReference, h: Array, frames: Iterable[tuple[int, NDArray[np.uint8]]]
                  ) -> Iterator[tuple[int, NDArray[np.uint8], Array, int, Array]]:
        """Follow a reference located by ``h`` in the first of ``frames`` into the next
        ones, as a chunk follows it (tracked points, snapped to the reference; aligned to
        it every ``anchor_interval`` frames and where tracking weakens); yields ``(index,
        frame, ref_from_undistorted, points, motion)`` (``motion``: the view's, into the
        frame, px, a vector) per following frame and stops at the first
        where neither holds (reading no further frames).  Hands a reference over from
        one chunk to the next, whose fresh search can miss a far or pale picture that
        was being followed."""
        s, prev, cfg = _State(h=h.copy()), None, self.cfg
        gate = MotionGate(self.camera.width, self.camera.height)
        for index, frame in frames:
            gray = np.ascontiguousarray(frame)
            gate.update(gray)
            if prev is None:
                self._seed_confirmed(ref, s, gray)
                s.origin, s.origin_gray = s.raw.copy(), gray
                prev = gray
                continue
            cv2.setRNGSeed(index)
            count = self._track(s, prev, gray, ref) if len(s.raw) else 0
            s.since_anchor += 1
            weak = count < cfg.min_tracked
            if ((weak or s.since_anchor >= cfg.anchor_interval)
                    and self._align_in_place(ref, s, gray, polish=cfg.polish and not weak)):
                count = len(s.raw)
            elif weak:
                break
            elif cfg.snap:
                self._snap_tracked(ref, s, gray)
            assert s.h is not None
            yield index, gray, s.h.copy(), count, gate.step.copy()
            prev = gray

    # ------------------------------------------------------------------ per frame
    def _step(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
              prev: NDArray[np.uint8] | None, search: _Searches) -> tuple[int, int]:
        cfg = self.cfg
        tracked = 0
        s.predicted = None
        if s.h is not None and prev is not None and len(s.raw):
            tracked = self._track(s, prev, gray, ref)
            if tracked >= cfg.min_kept:
                s.predicted = s.h.copy()
        s.since_anchor += 1
        s.since_search += 1
        s.since_window += 1
        weak = s.h is None or tracked < cfg.min_tracked
        if s.h is not None and (weak or s.since_anchor >= cfg.anchor_interval):
            if not weak and self._align_in_place(ref, s, gray, polish=cfg.polish):
                return REGISTERED, len(s.raw)
            est = self._anchor(ref, s, gray)
            if est:
                return REGISTERED, est.inliers
            if not weak:  # the alignment from it just failed: the tracked homography stands
                return TRACKED, tracked
            if self._moving_fast() and self._aligned_smeared(ref, s, gray, s.h):
                return TRACKED, len(s.raw)
            if self._align_in_place(ref, s, gray):
                return TRACKED, len(s.raw)
            if cfg.coast and self._coast(ref, s, gray, s.h if tracked >= cfg.min_kept else None, s.h,
                                         self.gate.step):
                return TRACKED, len(s.raw)
            if tracked >= cfg.min_kept:  # partly hidden (a person in front): keep following
                return TRACKED, tracked
            s.lost_h, s.motion_at_loss = s.h, self.gate.total
            s.h = None
            s.since_search = cfg.search_max_interval  # search again at once
        if s.h is None and self._search_due(s):
            s.since_search, s.motion_at_search = 0, self.gate.total
            s.sharpness_at_search, s.view_at_search = self.gate.sharpness, self.gate.small
            est = self._search(ref, s, gray, search)
            if est:
                self._anchor(ref, s, gray)  # refine at full resolution where possible
                return REGISTERED, est.inliers
        if s.h is None:
            return LOST, 0
        if cfg.snap and tracked:
            self._snap_tracked(ref, s, gray)
        return TRACKED, tracked

    def _snap_tracked(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8]) -> None:
        """Align a tracked frame to the reference itself: densely where that holds
        (:meth:`_snap_dense`, with ``snap_dense``), else by its tracked points
        (:meth:`_snap`); both from one view of the reference warped in by the tracked
        homography, which a failed dense alignment leaves as it was."""
        assert s.h is not None
        view = self._warp_reference(ref, s.h, gray)
        if view is not None and not (self.cfg.snap_dense and self._snap_dense(ref, s, view)):
            self._snap(ref, s, gray, view)

    def _coast(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8], tracked: Array | None,
               last: Array, motion: Array) -> bool:
        """Follow the reference by the blocks of it left in view (:meth:`_blocks_moved`),
        from where the ``tracked`` points put it or else from its ``last`` place (the
        neighbouring frame's) moved by ``motion`` (px, a vector: the view's, from there to
        here), again from each result (``coast_passes`` in all) until the blocks move it
        less than ``coast_settled_px``; their last places become its tracked points.  For
        a small picture half hidden by people while the view turns, whose tracked points
        die in the smear and whose hidden part spoils every alignment of the whole picture.
        Where it does not settle the state is left as it was."""
        cfg = self.cfg
        h = tracked if tracked is not None else self._moved(ref, last, _translation(motion))
        if s.coasted >= cfg.coast_max_frames or h is None:
            return False
        shares = cfg.blur_shares
        for _ in range(cfg.coast_passes):
            moved = self._blocks_moved(ref, gray, h, motion, shares)
            if moved is None:
                return False
            h, frame_xy, ref_xy, share, change = moved
            shares = (share,)
            if change < cfg.coast_settled_px:
                break
        else:
            return False
        s.h = h
        s.raw = frame_xy.astype(np.float32).reshape(-1, 1, 2)
        s.ref = ref_xy
        s.velocity = np.zeros_like(s.raw)
        s.origin, s.origin_gray = s.raw.copy(), gray
        s.coasted += 1
        return True

    def _blocks_moved(self, ref: PreparedReference, gray: NDArray[np.uint8], h: Array, motion: Array,
                      shares: tuple[float, ...]) -> tuple[Array, Array, Array, float, float] | None:
        """The reference warped into the frame by ``h`` and smeared along each of ``shares``
        of its ``motion`` between frames (px, a vector) in turn, each of its blocks is looked
        for around its place (:func:`~gazemap.tracking.blocks.block_shifts`); where enough
        agree on one move (:func:`~gazemap.tracking.blocks.agreeing`: a similarity, a shift
        where few hold), that move carries it.  Returns the moved ``ref_from_undistorted``,
        the agreeing blocks' places in the frame and their reference coordinates, the share
        that held and how far the map moved them (the largest move of an agreeing block,
        px); None where too few agree."""
        cfg = self.cfg
        view = self._warp_reference(ref, h, gray)
        if view is None:
            return None
        (x0, y0), crop, warped, inside, mx, my = view
        reach = max(2, int(round(cfg.coast_reach_px * self._px)))
        block = max(8, int(round(cfg.coast_block_px * self._px)))
        for share in shares:
            smeared, mask = _smeared(warped, inside, motion * share)
            if not mask.any():  # a small picture, eroded away by a long smear: no block to match
                continue
            smeared = _match_levels(smeared, crop, mask > 0)
            shifts = block_shifts(smeared, mask, gray, (x0, y0), block, reach, cfg.coast_min_texture)
            agree, moved = agreeing(shifts, cfg.coast_min_score, cfg.coast_agree_px, cfg.coast_affine_blocks)
            n = int(agree.sum())
            if n >= max(cfg.coast_min_blocks, cfg.coast_min_share * len(shifts)):
                break
        else:
            return None
        centre, shift = shifts[agree, :2], shifts[agree, 2:4]
        ref_xy = _ref_coords(mx, my, centre - [x0, y0]).astype(np.float64)
        out = self._moved(ref, h, moved)
        if out is None or not self._validated(Estimate(out, n, n), ref, ref_xy):
            return None
        frame_xy = centre + shift
        change = float(np.linalg.norm(centre @ moved[:, :2].T + moved[:, 2] - centre, axis=1).max())
        return out, frame_xy, ref_xy, share, change

    def _moved(self, ref: PreparedReference, h: Array, affine: Array) -> Array | None:
        """``ref_from_undistorted`` of the reference moved in the raw frame by the 2 x 3
        ``affine`` map; None where its outline leaves the lens's reach."""
        raw = self._outline_raw(ref, h)
        moved = raw @ affine[:, :2].T + affine[:, 2]
        und = self.camera.undistorted_from_raw(moved, self.p)
        ok = np.isfinite(und).all(axis=1)
        if ok.sum() < 4:
            return None
        out, _ = cv2.findHomography(und[ok], ref.outline[ok], 0)
        return None if out is None else out / out[2, 2]

    def _moving_fast(self) -> bool:
        """Whether the view moves by ``whole_min_motion`` of its width or more per frame."""
        return bool(np.hypot(*self.gate.step) >= self.cfg.whole_min_motion * self.camera.width)

    def _search_due(self, s: _State) -> bool:
        cfg = self.cfg
        sharper = self.gate.sharpness > 1.5 * s.sharpness_at_search  # motion blur has passed
        if s.since_search < (1 if sharper else cfg.search_interval):
            return False
        moved = self.gate.total - s.motion_at_search >= cfg.search_motion * self.camera.width
        changed = self.gate.changed(s.view_at_search, cfg.search_change)
        return moved or sharper or changed or s.since_search >= cfg.search_max_interval

    def _search(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                search: _Searches) -> Estimate:
        pts, signs = search.orb()
        q, t = ref.orb.match(signs, self.cfg.orb_ratio)
        est = self._accept(ref, s, gray, pts[q], ref.orb.points[t])
        if est:
            return est
        cfg = self.cfg
        if s.lost_h is not None and self.gate.total - s.motion_at_loss > cfg.lost_motion * self.camera.width:
            s.lost_h = None  # the view has moved on from where it was lost
        if s.lost_h is not None:
            est = self._anchor(ref, s, gray, s.lost_h)
            if est:
                s.lost_h = None
                return est
        moved = self.gate.total - s.motion_at_window >= cfg.window_motion * self.camera.width
        changed = self.gate.changed(s.view_at_window, cfg.window_change)
        if not (moved or changed or s.since_window >= cfg.window_max_interval):
            return est
        window = search.window()
        if window is None:
            return est
        s.since_window, s.motion_at_window = 0, self.gate.total
        s.view_at_window = self.gate.small
        est = self._register(ref, s, gray, window)
        if est or not cfg.whole_search or search.gaze is None:
            return est
        if not self._moving_fast():
            return est  # a sharp view: SIFT found what can be found
        return self._find_whole(ref, s, gray, search.gaze) or est

    def _find_whole(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                    gaze: Array) -> Estimate:
        """Find the reference as a whole picture around the gaze where its keypoints fail
        (alike blobs that the ratio test rejects, a smear): the reference, smeared along the
        view's motion, is matched as a template at the sizes of ``whole_widths``, and the
        best place is aligned to the frame as in backfill (:meth:`_whole_aligned`)."""
        for h in self._whole_candidates(ref, gray, gaze):
            if self._validated(Estimate(h, 4, 4), ref) and self._aligned_smeared(ref, s, gray, h):
                assert s.h is not None
                return Estimate(s.h, len(s.raw), len(s.raw))
        s.h = None
        return Estimate(None, 0, 0, "not found as a whole picture")

    def _aligned_smeared(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                         h: Array) -> bool:
        """Align the reference from ``h`` in a frame smeared by the view's motion (the
        warped reference smeared alike over each of ``blur_shares``, then not), kept only
        where pinned down (:meth:`_whole_aligned`); the aligned points are followed on.
        Where it fails the state is left as it was."""
        smears: list[Array | None] = [self.gate.step * share
                                      for share in sorted(self.cfg.blur_shares, reverse=True)]
        before = s.saved()
        for blur in smears + [None]:
            if self._whole_aligned(ref, s, gray, h, blur):
                s.since_anchor = 0
                s.origin, s.origin_gray = s.raw.copy(), gray
                return True
        s.restore(before)
        return False

    def _whole_aligned(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8], h: Array,
                       blur: Array | None) -> bool:
        """Align the reference from ``h`` (smeared by ``blur``), again from each result
        (``whole_passes``), and keep it only where it is pinned down: the frame correlates
        with it by ``blur_min_correlation`` and, shifted by a tenth of its size, by no more
        than ``whole_max_shifted`` of that.

        A pass that turns an alignment that holds (the whole picture correlates by
        ``blur_min_correlation``) into one that does not is dropped: ECC counts only the
        part of the picture still inside the frame crop it was given, and on a soft
        picture, which correlates almost as well a little off, a pass could run tens of
        pixels away (on an AMD EPYC, 74 reference px on the soft glow of the tests) while
        that part correlated at 0.996 and the whole picture at 0.66."""
        least = self.cfg.blur_min_correlation
        s.h = h
        if not self._refine(ref, s, gray, levels=3, blur=blur):
            return False
        assert s.h is not None
        peak, shifted = self._distinctness(ref, s.h, gray, blur)
        for _ in range(self.cfg.whole_passes):  # each pass starts closer: more precise
            before = s.saved()
            if self._refine(ref, s, gray, levels=3, blur=blur):
                assert s.h is not None
                after = self._distinctness(ref, s.h, gray, blur)
                if after[0] >= least or peak < least:
                    peak, shifted = after
                    continue
            s.restore(before)
        return peak >= least and shifted <= self.cfg.whole_max_shifted * peak

    def _distinctness(self, ref: PreparedReference, h: Array, gray: NDArray[np.uint8],
                      blur: Array | None) -> tuple[float, float]:
        """Correlation of the frame with the reference warped by ``h`` (smeared by
        ``blur``), and the highest with it shifted by a tenth of its size up, down, left or
        right."""
        view = self._warp_reference(ref, h, gray)
        if view is None:
            return 0.0, 1.0
        _, crop, warped, inside, _, _ = view
        warped, inside = _smeared(warped, inside, blur)
        ys, xs = np.nonzero(inside)
        if len(xs) < 400:
            return 0.0, 1.0
        d = max(2, int(0.1 * min(np.ptp(xs), np.ptp(ys))))
        shifts = ((d, 0), (-d, 0), (0, d), (0, -d))
        shifted = [_correlation(warped, crop, xs, ys, dx, dy) for dx, dy in shifts]
        return _correlation(warped, crop, xs, ys, 0, 0), max(shifted)

    def _whole_candidates(self, ref: PreparedReference, gray: NDArray[np.uint8],
                          gaze: Array) -> list[Array]:
        """``ref_from_undistorted`` of the places around the gaze where the reference, seen
        upright, fits best as a template (``whole_candidates`` of them, best first)."""
        cfg, cam = self.cfg, self.camera
        scale = cfg.whole_scale
        around = _box_around(gaze, 0.5 * cfg.whole_window * cam.width, cam.width, cam.height)
        if around is None:
            return []
        x0, y0, x1, y1 = around
        win = cv2.resize(gray[y0:y1, x0:x1], None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        rw, rh = ref.reference.size
        smear = self.gate.step * scale * 0.5  # about the middle of the exposures' smear
        found = []
        for width in np.geomspace(*cfg.whole_widths, cfg.whole_sizes) * cam.width * scale:
            tw, th = int(round(width)), int(round(width * rh / rw))
            if tw >= win.shape[1] or th >= win.shape[0] or min(tw, th) < 8:
                continue
            t = cv2.resize(ref.reference.gray, (tw, th), interpolation=cv2.INTER_AREA)
            if np.hypot(*smear) >= 2.0:
                t = cv2.filter2D(t, -1, _line_kernel(smear), borderType=cv2.BORDER_REPLICATE)
            score = cv2.matchTemplate(win, t, cv2.TM_CCOEFF_NORMED)
            _, best, _, (bx, by) = cv2.minMaxLoc(score)
            if best >= cfg.whole_min_score:
                found.append((best, bx, by, tw, th))
        found.sort(key=lambda c: -c[0])
        out = []
        for _, bx, by, tw, th in found[:cfg.whole_candidates]:
            box = np.array([[bx, by], [bx + tw, by], [bx + tw, by + th], [bx, by + th]], np.float64)
            raw = box / scale + [x0, y0]
            und = cam.undistorted_from_raw(raw, self.p)
            if not np.isfinite(und).all():
                continue
            corners = np.array([[0, 0], [rw, 0], [rw, rh], [0, rh]], np.float32)
            out.append(cv2.getPerspectiveTransform(und.astype(np.float32), corners).astype(np.float64))
        return out

    def _track(self, s: _State, prev: NDArray[np.uint8], gray: NDArray[np.uint8],
               ref: PreparedReference) -> int:
        """Follow the points into ``gray``: from the frame they were seeded in where the
        state keeps it (one flow step from the registration, so tracking errors do not add
        up between anchor frames), else from ``prev``; guessed where they were plus their
        last motion."""
        cfg = self.cfg
        src_img, src = prev, s.raw
        if s.origin is not None and s.origin_gray is not None:
            src_img, src = s.origin_gray, s.origin
        guess = (s.raw + s.velocity).astype(np.float32)
        x0, y0, x1, y1 = self._crop(np.vstack([src.reshape(-1, 2), guess.reshape(-1, 2)]),
                                    margin=2.0 * cfg.lk_window)
        off = np.array([x0, y0], np.float32)
        a, b = src_img[y0:y1, x0:x1], gray[y0:y1, x0:x1]
        nxt, good = followed(a, b, src - off, guess - off, cfg.lk_window, cfg.lk_levels, cfg.fb_max_px)
        self._keep(s, good, nxt + off)
        if len(s.raw) < cfg.min_kept:
            return len(s.raw)
        und = self.camera.undistorted_from_raw(s.raw.reshape(-1, 2), self.p)
        est, inl = estimate(und, s.ref, cfg.track_ransac_px * self._px, cfg.min_kept, 0.5)
        if est:
            est = self._validated(est, ref, s.ref[inl])
        if not est:
            return 0
        self._keep(s, inl)
        s.h = est.h
        return est.inliers

    @staticmethod
    def _keep(s: _State, keep: NDArray[np.bool_] | NDArray[np.intp],
              moved_to: NDArray[np.float32] | None = None) -> None:
        """Keep the points selected by ``keep``, moved to ``moved_to`` where given."""
        if moved_to is not None:
            s.velocity = (moved_to - s.raw)[keep]
            s.raw = moved_to[keep]
        else:
            s.raw, s.velocity = s.raw[keep], s.velocity[keep]
        s.ref = s.ref[keep]
        if s.origin is not None:
            s.origin = s.origin[keep]

    def _crop(self, pts: NDArray[np.floating], margin: float) -> tuple[int, int, int, int]:
        """Bounding box of points plus ``margin`` (and the flow's reach), in the frame."""
        reach = margin * 2 ** self.cfg.lk_levels / 2
        pts = pts[np.isfinite(pts).all(axis=1)]
        lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
        x0, y0 = max(0, int(lo[0])), max(0, int(lo[1]))
        x1 = min(self.camera.width, int(np.ceil(hi[0])) + 1)
        y1 = min(self.camera.height, int(np.ceil(hi[1])) + 1)
        return x0, y0, x1, y1

    # ------------------------------------------------------------------ registration
    def _anchor(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                h: Array | None = None) -> Estimate:
        """Register in the region where the reference is expected (by ``s.h``, or ``h``),
        at full resolution."""
        h = s.h if h is None else h
        assert h is not None
        box = self._region(ref, h, pad=0.15)
        if box is None:
            return Estimate(None, 0, 0, "reference out of view")
        x0, y0, x1, y1 = box
        area = (x1 - x0) * (y1 - y0)
        scale = float(min(1.0, np.sqrt(420.0 * 420.0 * min(self._px, 1.0)**2 / max(area, 1))))
        feats = detect(gray[y0:y1, x0:x1], self.cfg.frame_features, None, scale,
                       self.cfg.sift_contrast)
        feats = Features(feats.points + [x0, y0], feats.descriptors)
        return self._register(ref, s, gray, feats)

    def _align_in_place(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                        polish: bool = False) -> bool:
        """Align the reference itself to the frame from where it is followed (its corners
        by Lucas-Kanade; then densely with ``polish``), and follow it from this frame on:
        anchored to the reference, not to earlier frames, so no error accumulates.

        The anchor frames' registration while tracking holds: starting from the tracked
        homography it needs no keypoints, which fail on a picture stretched at the edge of
        a fisheye view (the walk scene's last fifth 0.075 -> 0.044 % on such a picture).
        Where the tracked points run out, the fallback after keypoints failed (a pale or
        far picture gives too few).  Only the corners' alignment counts: the dense
        fallback, started from a frame-old estimate without keypoints to confirm it,
        settled 2 % of the width off on a far, dark picture of the walk scene."""
        h0 = s.h
        if not self._refine(ref, s, gray, dense=False, polish=polish):
            s.h = h0
            return False
        s.since_anchor = 0
        s.origin, s.origin_gray = s.raw.copy(), gray
        return True

    def _register(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                  feats: Features) -> Estimate:
        q, t = ref.index.match(feats, self.cfg.ratio)
        return self._accept(ref, s, gray, feats.points[q], ref.index.features.points[t])

    def _accept(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                frame_pts: Array, ref_pts: Array) -> Estimate:
        """Estimate ``ref_from_undistorted`` from matches; on success take it, align the
        reference from it (:meth:`_refine`), and seed the tracked points from the alignment,
        or, where it fails, from the keypoints' homography (those the reference confirms)."""
        cfg = self.cfg
        if len(frame_pts) < cfg.min_inliers:
            return Estimate(None, 0, len(frame_pts), "too few matches")
        und = self.camera.undistorted_from_raw(frame_pts, self.p)
        finite = np.isfinite(und).all(axis=1)
        est, inl = estimate(und[finite], ref_pts[finite], cfg.ransac_px * self._px,
                            cfg.min_inliers, cfg.min_inlier_ratio)
        if est:
            est = self._validated(est, ref, ref_pts[finite][inl])
        if est:
            s.h, s.since_anchor = est.h, 0
            if not self._refine(ref, s, gray, polish=self.cfg.polish):
                self._seed_confirmed(ref, s, gray)
            s.origin, s.origin_gray = s.raw.copy(), gray
        return est

    def _realign(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8], later: list[Array],
                 step: int) -> bool:
        """Align the reference in a frame (``step`` frames before the newest) where tracking
        back failed, starting from where it is predicted: moved as the gaze moved (the eye
        keeps fixating the reference while the head turns) or as in the two later frames."""
        guesses: list[Array] = []
        g = self.gaze_history
        before, after = (g[-step - 1], g[-step]) if len(g) > step else (None, None)
        if before is not None and after is not None:
            shift = np.eye(3)
            shift[:2, 2] = after - before  # frame j -> frame j+1, by the gaze
            guesses.append(later[0] @ shift)
        extrapolated = _extrapolate(later)
        if extrapolated is not None:
            guesses.append(extrapolated)
        for h in guesses:
            s.h = h / h[2, 2]
            if self._refine_blurred(ref, s, gray, later[0]):
                return True
        return False

    def _refine_blurred(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                        h_next: Array) -> bool:
        """:meth:`_refine` for a frame that may be smeared by motion: the warped reference
        is smeared alike, along the reference's motion to the next frame (``h_next``),
        over each share of the frame interval in ``TrackerConfig.blur_shares``."""
        if self._refine(ref, s, gray, levels=3):
            return True
        assert s.h is not None
        h0 = s.h
        a, b = self._outline_raw(ref, h0), self._outline_raw(ref, h_next)
        ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
        if not ok.any():
            return False
        d = np.median(b[ok] - a[ok], axis=0)
        for share in self.cfg.blur_shares:
            s.h = h0
            if self._refine(ref, s, gray, levels=3, blur=d * share):
                return True
        s.h = h0
        return False

    def _refine(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                levels: int = 2, blur: Array | None = None, dense: bool = True,
                polish: bool = False, dense_only: bool = False) -> bool:
        """Align the reference, warped into the frame by ``s.h``, to the frame with
        Lucas-Kanade on its corners: sub-pixel correspondences over the whole picture.
        ``blur`` (px, a vector) smears the warped reference along a line first, as motion
        smears the frame.  On success ``s.h`` is re-estimated from the correspondences
        and they become the tracked points.  ``dense`` allows the dense fallback where the
        corners do not pin the reference down; ``polish`` follows a corner alignment with a
        dense one (:meth:`_polish`); ``dense_only`` aligns densely at once."""
        assert s.h is not None
        view = self._warp_reference(ref, s.h, gray)
        if view is None:
            return False
        (x0, y0), crop, warped, inside, mx, my = view
        warped, inside = _smeared(warped, inside, blur)
        sel = inside > 0
        if blur is not None and np.hypot(*blur) >= 2.0 and np.count_nonzero(inside) < 400:
            return False
        warped = _match_levels(warped, crop, sel)
        if blur is not None or dense_only:
            return self._refine_ecc(ref, s, warped, crop, inside, mx, my, x0, y0)
        if self._align_corners(ref, s, warped, crop, inside, mx, my, x0, y0, levels):
            if polish:
                self._polish(ref, s, gray)
            return True
        if not dense:
            return False
        # the corners do not pin the reference down (they slide along long straight edges):
        # align it densely and track corners seeded from the result that it confirms
        if not self._refine_ecc(ref, s, warped, crop, inside, mx, my, x0, y0):
            return False
        self._seed_confirmed(ref, s, gray)
        return True

    def _warp_reference(self, ref: PreparedReference, h: Array,
                        gray: NDArray[np.uint8]) -> _View | None:
        """The reference warped into the frame by ``h``, over the crop of ``gray`` around
        its outline: the crop's origin (x0, y0), the crop, the warped image, the mask of
        where it holds the reference, and the reference coordinates of every crop pixel
        (None where too little of it is in view)."""
        raw = self._outline_raw(ref, h)
        ok = np.isfinite(raw).all(axis=1)
        if ok.sum() < 3:
            return None
        x0, y0, x1, y1 = self._crop(raw[ok], margin=0.0)
        if x1 - x0 < 24 or y1 - y0 < 24:
            return None
        mx, my = self._ref_maps(h, x0, y0, x1, y1)
        step = np.hypot(np.diff(mx[mx.shape[0] // 2]), np.diff(my[my.shape[0] // 2]))
        level = int(np.clip(np.floor(np.log2(max(float(np.nanmedian(step)), 1.0))), 0,
                            len(ref.pyramid) - 1))
        f = 2.0**level  # pyrDown keeps every other pixel: level pixel i is pixel i * f
        warped = cv2.remap(ref.pyramid[level], (mx / f).astype(np.float32), (my / f).astype(np.float32),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        w, hh = ref.reference.size
        inside = ((mx > 1) & (mx < w - 2) & (my > 1) & (my < hh - 2)).astype(np.uint8) * 255
        if ref.reference.mask is not None:  # a keyframe's plane: only its own region
            outside = cv2.remap(ref.reference.mask, mx, my, cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0) == 0
            inside[outside] = 0
        inside = cv2.erode(inside, np.ones((7, 7), np.uint8))
        if np.count_nonzero(inside) < 400:
            return None
        return (x0, y0), gray[y0:y1, x0:x1], warped, inside, mx, my

    def _polish(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8]) -> None:
        """Align the reference densely from where its corners put it, and seed the tracked
        points afresh from that (those the warped reference confirms); left as it was
        where the dense alignment fails.  Every pixel's intensity pins a picture down
        better than its corners do: registered frames of the walk scene 0.019-0.039
        instead of 0.029-0.085 % of the width off, the smooth, dark retina gaining most.
        (Keeping the corners and giving them reference coordinates from the dense
        alignment instead was less precise.)"""
        kept = (s.h, s.raw, s.ref, s.velocity, s.origin)
        if self._refine(ref, s, gray, dense_only=True):
            self._seed_confirmed(ref, s, gray)
        else:
            s.h, s.raw, s.ref, s.velocity, s.origin = kept

    def _seed_confirmed(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8]) -> None:
        """Seed corners on the frame from a dense alignment (:meth:`_seed`) and keep those
        that the warped reference confirms: Lucas-Kanade from it to the frame stays within
        ``fb_max_px`` of each.  Corners seeded on the frame may lie on someone in front of
        the picture; unchecked, they drag the homography along with the passer-by."""
        self._seed(ref, s, gray)
        flow = self._flow_from_reference(ref, s, gray, levels=1)
        if flow is not None:
            self._keep(s, flow.held)

    def _snap(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8], view: _View) -> None:
        """Re-estimate a tracked frame's homography from its tracked points aligned to the
        reference itself, warped into the frame by the tracked homography (one Lucas-Kanade
        level, both images high-passed so that shading across the picture does not pull
        the points; the frame fills the warped image around the picture, so that windows
        at its border compare like with like).  The points themselves are followed on as
        before.  Anchored on the reference in every frame, not only at registrations:
        walk median 0.053 -> 0.039 %, p95 0.42 -> 0.33 %; fast median 0.050 -> 0.041 % of
        the width.  Frames filled in backwards (:meth:`_backfill`, smeared by motion) are
        not snapped.  ``view``: the reference warped into the frame by ``s.h``
        (:meth:`_warp_reference`)."""
        cfg = self.cfg
        flow = self._flow_from_reference(ref, s, gray, levels=0, fill=True,
                                         highpass=cfg.snap_highpass_px, view=view)
        if flow is None:
            return
        hh, ww = flow.inside.shape
        in_crop = (flow.start >= 0).all(axis=1) & (flow.start < [ww - 1, hh - 1]).all(axis=1)
        use = flow.held & in_crop
        q = np.round(flow.start[use]).astype(int)
        use[use] = flow.inside[q[:, 1], q[:, 0]] > 0
        if use.sum() < cfg.min_inliers:
            return
        ref_xy = _ref_coords(flow.mx, flow.my, flow.start[use])
        est, _ = self._fit(ref, flow.end[use] + flow.origin, ref_xy, cfg.min_tracked)
        if est:
            s.h = est.h

    def _snap_dense(self, ref: PreparedReference, s: _State, view: _View) -> bool:
        """Align the reference densely (ECC) from where tracking put it, both images
        divided by their blur of ``snap_dense_flatten_px`` (vignetting's shading out), and
        take the homography of that alignment (the tracked points are followed on as
        before); False where it fails, ``s.h`` then as it was.  ``view`` as for
        :meth:`_snap`."""
        (x0, y0), crop, warped, inside, mx, my = view
        # the frame fills the warped image around the picture, so that the blur divided
        # out near its outline is the frame's there too
        filled = np.where(inside > 0, _match_levels(warped, crop, inside > 0), crop)
        scale = _work_scale(inside.shape, self.cfg.dense_max_px)
        (filled, crop), small = _reduced((filled, crop), inside, scale)
        sigma = self.cfg.snap_dense_flatten_px * scale
        pairs = self._ecc_pairs(_flattened(filled, sigma), _flattened(crop, sigma), inside, mx, my,
                                x0, y0, self.cfg.snap_dense_iterations, small)
        if pairs is None:
            return False
        est, _ = self._fit(ref, *pairs, self.cfg.min_inliers)
        if est:
            s.h = est.h
        return bool(est)

    def _fit(self, ref: PreparedReference, frame_raw: Array, ref_xy: Array,
             least: int) -> tuple[Estimate, NDArray[np.intp]]:
        """The validated homography of correspondences (raw frame pixels, reference pixels)
        with at least ``least`` inliers (half of them or more), and the inliers' indices."""
        und = self.camera.undistorted_from_raw(frame_raw, self.p)
        fin = np.isfinite(und).all(axis=1)
        est, inl = estimate(und[fin], ref_xy[fin], self.cfg.track_ransac_px * self._px, least, 0.5)
        if est:
            est = self._validated(est, ref, ref_xy[fin][inl])
        return est, np.nonzero(fin)[0][inl]

    def _flow_from_reference(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8],
                             levels: int, fill: bool = False, highpass: float = 0.0,
                             view: _View | None = None) -> _Flow | None:
        """Lucas-Kanade from the reference, warped into the frame by ``s.h``, to the frame,
        starting at the tracked points where they are (``levels`` pyramid levels); with
        ``fill`` the frame fills the warped image outside the picture, with ``highpass``
        (px) both lose their shading (a Gaussian of that sigma subtracted); ``view``: the
        reference warped in by ``s.h``, where already at hand."""
        assert s.h is not None
        if not len(s.raw):
            return None
        if view is None:
            view = self._warp_reference(ref, s.h, gray)
        if view is None:
            return None
        (x0, y0), crop, warped, inside, mx, my = view
        warped = _match_levels(warped, crop, inside > 0)
        if fill:
            warped = np.where(inside > 0, warped, crop)
        if highpass > 0:
            warped, crop = _highpass(warped, highpass), _highpass(crop, highpass)
        p = (s.raw.reshape(-1, 2) - [x0, y0]).astype(np.float32).reshape(-1, 1, 2)
        win = (self.cfg.lk_window,) * 2
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03)
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(warped, crop, p, p.copy(), winSize=win, maxLevel=levels,
                                              criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        moved = np.linalg.norm((nxt - p).reshape(-1, 2), axis=1)
        held = ok.ravel().astype(bool) & (moved < self.cfg.fb_max_px)
        return _Flow(np.array([x0, y0], np.float64), p.reshape(-1, 2), nxt.reshape(-1, 2), held,
                     inside, mx, my)

    def _align_corners(self, ref: PreparedReference, s: _State, warped: NDArray[np.uint8],
                       crop: NDArray[np.uint8], inside: NDArray[np.uint8], mx: NDArray[np.float32],
                       my: NDArray[np.float32], x0: int, y0: int, levels: int) -> bool:
        """Lucas-Kanade from the warped reference's corners to the frame crop (forward-
        backward checked); the correspondences are adopted when they give a valid homography."""
        area = float(np.count_nonzero(inside))
        spacing = max(3.0, 0.5 * np.sqrt(area / self.cfg.track_points))
        pts = cv2.goodFeaturesToTrack(warped, self.cfg.track_points, 0.005, spacing, mask=inside,
                                      blockSize=5)
        if pts is None or len(pts) < self.cfg.min_inliers:
            return False
        win = (self.cfg.lk_window,) * 2
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        nxt, ok1, _ = cv2.calcOpticalFlowPyrLK(warped, crop, pts, None, winSize=win,
                                               maxLevel=levels, criteria=crit)
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(crop, warped, nxt, None, winSize=win,
                                                maxLevel=levels, criteria=crit)
        fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
        good = ok1.ravel().astype(bool) & ok2.ravel().astype(bool) & (fb < 0.5)
        if good.sum() < self.cfg.min_inliers:
            return False
        ref_xy = _ref_coords(mx, my, pts.reshape(-1, 2)[good])
        return self._adopt(ref, s, nxt.reshape(-1, 2)[good] + [x0, y0], ref_xy)

    def _adopt(self, ref: PreparedReference, s: _State, frame_raw: Array, ref_xy: Array) -> bool:
        """Take the homography of correspondences (raw frame pixels, reference pixels) when
        it is valid; its inliers become the tracked points."""
        est, keep = self._fit(ref, frame_raw, ref_xy, self.cfg.min_inliers)
        if not est:
            return False
        s.h = est.h
        s.raw = frame_raw[keep].astype(np.float32).reshape(-1, 1, 2)
        s.ref = ref_xy[keep]
        s.velocity = np.zeros_like(s.raw)
        s.origin = None
        s.coasted = 0
        return True

    def _refine_ecc(self, ref: PreparedReference, s: _State, warped: NDArray[np.uint8],
                    crop: NDArray[np.uint8], inside: NDArray[np.uint8], mx: NDArray[np.float32],
                    my: NDArray[np.float32], x0: int, y0: int) -> bool:
        """Dense alignment (ECC, Evangelidis & Psarakis 2008) of the warped reference to the
        frame crop, using every pixel's intensity: for smeared frames (corners and blobs are
        gone, intensities remain) and where corners slide along edges."""
        scale = _work_scale(inside.shape, self.cfg.dense_max_px)
        (warped, crop), small = _reduced((warped, crop), inside, scale)
        pairs = self._ecc_pairs(warped, crop, inside, mx, my, x0, y0, small=small)
        return pairs is not None and self._adopt(ref, s, *pairs)

    def _ecc_pairs(self, warped: NDArray[np.uint8] | NDArray[np.float32],
                   crop: NDArray[np.uint8] | NDArray[np.float32], inside: NDArray[np.uint8],
                   mx: NDArray[np.float32], my: NDArray[np.float32], x0: int,
                   y0: int, iterations: int = 60,
                   small: tuple[NDArray[np.uint8], Array] | None = None) -> tuple[Array, Array] | None:
        """ECC's alignment of the warped reference to the frame crop as correspondences
        (raw frame pixels, reference pixels) on a 12 x 12 grid of it; None where it fails
        or correlates below ``blur_min_correlation``.  With ``small`` (the mask of the
        crop reduced by :func:`_reduced` and ``small_from_crop``), ``warped`` and ``crop``
        are the reduced images and the alignment is carried back to the crop's pixels."""
        mask, small_from_crop = small if small is not None else (inside, np.eye(3))
        warp = np.eye(3, dtype=np.float32)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, 1e-5)
        try:
            cc, warp = cv2.findTransformECC(warped, crop, warp, cv2.MOTION_HOMOGRAPHY, crit, mask, 5)
        except cv2.error:
            return None
        if cc < self.cfg.blur_min_correlation:
            return None
        warp = np.linalg.inv(small_from_crop) @ warp.astype(np.float64) @ small_from_crop
        hh, ww = inside.shape
        # on whole crop pixels, where the maps give each point's reference coordinates
        gx, gy = np.meshgrid(np.linspace(0, ww - 1, 12).round().astype(int),
                             np.linspace(0, hh - 1, 12).round().astype(int))
        keep = inside[gy, gx].ravel() > 0
        cx, cy = gx.ravel()[keep], gy.ravel()[keep]
        if len(cx) < self.cfg.min_inliers:
            return None
        frame_xy = apply(warp, np.column_stack([cx, cy])) + [x0, y0]
        return frame_xy, np.column_stack([mx[cy, cx], my[cy, cx]])

    def _ref_maps(self, h: Array, x0: int, y0: int, x1: int,
                  y1: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Reference pixel of every raw pixel of a crop, from a coarse grid (smooth) whose
        nodes sit on every ``lattice.step``-th pixel from the crop's corner."""
        step = self.lattice.step
        nx, ny = -(-(x1 + step - x0) // step), -(-(y1 + step - y0) // step)
        ref = apply(h, self.lattice.grid(x0, y0, nx, ny).reshape(-1, 2))
        ref = np.nan_to_num(ref, nan=-1e4).reshape(ny, nx, 2).astype(np.float32)
        # the coarse grid's nodes sit at crop pixels 0, step, 2*step...; sample it there
        fx = (np.arange(x1 - x0, dtype=np.float32) / step)
        fy = (np.arange(y1 - y0, dtype=np.float32) / step)
        mxg, myg = np.meshgrid(fx, fy)
        mx = cv2.remap(ref[..., 0], mxg, myg, cv2.INTER_LINEAR)
        my = cv2.remap(ref[..., 1], mxg, myg, cv2.INTER_LINEAR)
        return mx, my

    def _validated(self, est: Estimate, ref: PreparedReference, seen: Array | None = None) -> Estimate:
        """``est``, or a failed estimate saying why its outline cannot be a view of the
        reference; ``seen``: the reference points it rests on (see :func:`plausible`)."""
        assert est.h is not None
        try:
            frame_from_ref = np.linalg.inv(est.h)
        except np.linalg.LinAlgError:
            return Estimate(None, est.inliers, est.matches, "singular")
        why = plausible(frame_from_ref, ref.reference.size, self.camera.width * self.p[0, 0]
                        / self.camera.camera_matrix[0, 0], self.cfg.min_scale, self.cfg.max_anisotropy,
                        ref.region, seen)
        return Estimate(None, est.inliers, est.matches, why) if why else est

    def _outline_raw(self, ref: PreparedReference, h: Array) -> Array:
        return self._raw_of(h, ref.outline)

    def _raw_of(self, h: Array, ref_xy: Array) -> Array:
        """Raw frame pixels of reference points ``ref_xy`` (N, 2) where ``h`` places them."""
        return self.camera.raw_from_undistorted(apply(np.linalg.inv(h), ref_xy), self.p)

    def _region(self, ref: PreparedReference, h: Array, pad: float) -> tuple[int, int, int, int] | None:
        raw = self._outline_raw(ref, h)
        raw = raw[np.isfinite(raw).all(axis=1)]
        if len(raw) < 3:
            return None
        lo, hi = raw.min(axis=0), raw.max(axis=0)
        margin = (hi - lo) * pad
        x0, y0 = np.maximum(np.floor(lo - margin), 0).astype(int)
        x1 = int(min(np.ceil(hi[0] + margin[0]), self.camera.width))
        y1 = int(min(np.ceil(hi[1] + margin[1]), self.camera.height))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        return x0, y0, x1, y1

    def _seed(self, ref: PreparedReference, s: _State, gray: NDArray[np.uint8]) -> None:
        """Corners inside the reference's outline, with reference coordinates from s.h."""
        assert s.h is not None
        raw = self._outline_raw(ref, s.h)
        ok = np.isfinite(raw).all(axis=1)
        s.raw, s.ref = np.zeros((0, 1, 2), np.float32), np.zeros((0, 2))
        s.velocity, s.origin, s.coasted = s.raw.copy(), None, 0
        if ok.sum() < 3:
            return
        x0, y0, x1, y1 = self._crop(raw[ok], margin=0.0)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(mask, [np.round(raw[ok] - [x0, y0]).astype(np.int32)], 255)
        mask = cv2.erode(mask, np.ones((5, 5), np.uint8))
        area = float(np.count_nonzero(mask))
        spacing = max(3.0, 0.5 * np.sqrt(area / self.cfg.track_points))
        pts = cv2.goodFeaturesToTrack(gray[y0:y1, x0:x1], self.cfg.track_points, 0.005, spacing,
                                      mask=mask, blockSize=5)
        if pts is None:
            return
        pts = pts.reshape(-1, 2).astype(np.float64) + [x0, y0]
        und = self.camera.undistorted_from_raw(pts, self.p)
        finite = np.asarray(np.isfinite(und).all(axis=1), bool)
        ref_xy = apply(s.h, np.where(finite[:, None], und, 0.0))
        good = finite & in_mask(ref.reference.mask, ref_xy)
        s.raw = pts[good].astype(np.float32).reshape(-1, 1, 2)
        s.ref = ref_xy[good]
        s.velocity = np.zeros_like(s.raw)
