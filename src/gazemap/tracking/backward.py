"""Following a reference backwards through frames a chunk has already passed: through
the frames where a newly found reference was missed (:func:`backfill`), by the camera's
turn where its own points fail (:func:`turned_back`), and from a registration back
through the frames tracked since the one before, settling their drift
(:func:`settle_back`)."""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from .._imaging import inside as in_image
from ..geometry import apply
from .align import refine_blurred
from .coast import coast
from .motion import extrapolate
from .points import track
from .prepared import PreparedReference
from .state import LOST, REGISTERED, TRACKED, Array, ChunkState, Context, RefState, Saved
from .turn import turn_between
from .view import disagreement, from_corners, raw_of, region_seen

__all__ = ["backfill", "turned_back", "settle_back", "realign"]


def backfill(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState, k: int,
             history: deque[NDArray[np.uint8]], hs: Array, st: NDArray[np.int8],
             inl: NDArray[np.int32]) -> list[int]:
    """Locate a newly found reference backwards through the frames where it was
    missed (motion blur while the head turned onto it, typically); returns them.

    Each earlier frame is tracked from the later one; where the blur defeats that,
    the reference is aligned directly, from the homography extrapolated at the
    motion of the two later frames."""
    back = RefState(s.ref_from_undistorted, s.raw.copy(), s.ref.copy(), np.zeros_like(s.raw))
    frames = list(history)
    filled: list[int] = []
    later: list[Array] = [s.ref_from_undistorted] if s.ref_from_undistorted is not None else []
    for step in range(1, len(frames)):
        j = k - step
        if j < 0 or st[j] != LOST or not later:
            break
        before = back.saved()
        count = track(ctx, back, frames[-step], frames[-step - 1], ref) if len(back.raw) else 0
        turned = turned_back(ctx, chunk, ref, back, step, frames, later[0], j, before, count,
                                   ctx.cfg.turn_min_motion_px)
        if turned is None and count < ctx.cfg.min_tracked:
            tracked = back.saved()
            if realign(ctx, chunk, ref, back, frames[-step - 1], later, step):
                count = len(back.raw)
            elif (ctx.cfg.coast and len(chunk.view_motion) > step  # motion from this frame to the next
                  and coast(ctx, ref, back, frames[-step - 1], tracked[0] if count >= ctx.cfg.min_kept
                                  else None, later[0], -chunk.view_motion[-step])):
                count = len(back.raw)
            elif count >= ctx.cfg.min_kept:  # partly hidden (a person in front): follow on
                back.restore(tracked)
            else:  # nothing else holds: the turn, in slower views too
                turned = turned_back(ctx, chunk, ref, back, step, frames, later[0], j, before, 0,
                                           ctx.cfg.turn_fallback_motion_px) or False
        if turned is False:
            break
        if turned:
            count = len(back.raw)
        assert back.ref_from_undistorted is not None
        hs[j], st[j], inl[j] = back.ref_from_undistorted, TRACKED, count
        later.insert(0, back.ref_from_undistorted)
        filled.append(j)
    return filled


def turned_back(ctx: Context, chunk: ChunkState, ref: PreparedReference, back: RefState, step: int,
                frames: list[NDArray[np.uint8]], h_next: Array, j: int,
                before: Saved, count: int, least: float) -> bool | None:
    """Where the view turned into frame ``j`` of the chunk, ``step`` frames before the
    newest, by ``least`` (px@1280) or more, and tracking the reference's own points
    into it (``count`` of them held; ``before``: the state before) failed or put it
    more than ``turn_agree_px`` off where the camera's turn from the frame after it
    puts it (:func:`~gazemap.tracking.turn.turn_between`), place it by that turn and
    put its points there: True, or False where fewer than ``min_kept`` of them are
    then in view (the turn brought the reference into view there: following back
    ends); None (tracking stands) otherwise.  In a smear the reference's own points
    are too few or too soft for the eight parameters of a homography; the whole
    view's turn has three.  But a turn is not a step, and the points that give it may
    be people walking past: where tracking holds and agrees it stands, as it also
    follows the head's step between frames, which the turn alone misses."""
    cfg = ctx.cfg
    if len(chunk.view_motion) <= step:
        return None
    motion = chunk.view_motion[-step]  # from this frame to the next
    if np.hypot(*motion) < least * ctx.px:
        return None
    if j not in chunk.turns:
        chunk.turns[j] = turn_between(ctx.camera, ctx.p, frames[-step], frames[-step - 1], -motion,
                                     cfg, ctx.px)
    turn = chunk.turns[j]
    if turn is None:
        return None
    h = h_next @ np.linalg.inv(turn)
    h /= h[2, 2]
    if count >= cfg.min_tracked and back.ref_from_undistorted is not None and \
            disagreement(ctx, ref, back.ref_from_undistorted, h) <= cfg.turn_agree_px:
        return None  # tracking held and agrees: it sees the step of the head, too
    back.restore(before)
    back.ref_from_undistorted = h
    raw = raw_of(ctx, back.ref_from_undistorted, back.ref)
    seen = in_image(raw, (ctx.camera.width, ctx.camera.height))
    back.raw = raw[seen].astype(np.float32).reshape(-1, 1, 2)
    back.ref, back.velocity = back.ref[seen], np.zeros_like(back.raw)
    back.origin = back.origin_gray = None  # placed in this frame: followed on from it
    return len(back.raw) >= cfg.min_kept


def settle_back(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState, k: int,
                history: deque[NDArray[np.uint8]], hs: Array, st: NDArray[np.int8]) -> list[int]:
    """Where the registration of frame ``k`` may find the reference off where its
    tracked points put it (they did by ``settle_min_px`` or more, or were lost) after
    the view moved ``settle_min_motion_px`` or more in a frame, follow it back from there
    through the frames tracked since the previous registration, and put each between
    its two estimates, the one followed back weighing ``d_fwd² / (d_fwd² + d_back²)``
    (d: frames from each registration): points followed from a registration through a
    smear slide on the picture a little more with each frame, and those followed back
    from this one are the better the nearer it.  Where following back fails part of
    the way, the frames before are slid on the reference by their share of the
    correction where it stopped; where it agrees with the frame's estimate at once,
    nothing is moved.  Returns the frames moved."""
    cfg = ctx.cfg
    a = k - 1
    while a >= 0 and st[a] == TRACKED and k - a <= cfg.backfill_frames:
        a -= 1
    if s.ref_from_undistorted is None or a < 0 or st[a] != REGISTERED or a == k - 1:
        return []
    motion = list(chunk.view_motion)[-(k - a):]
    if max((np.hypot(*m) for m in motion), default=0.0) < cfg.settle_min_motion_px * ctx.px:
        return []
    if (s.predicted is not None
            and disagreement(ctx, ref, s.predicted, s.ref_from_undistorted) < cfg.settle_min_px):
        return []
    back = RefState(s.ref_from_undistorted, s.raw.copy(), s.ref.copy(), np.zeros_like(s.raw), s.raw.copy(),
                    history[-1])
    moved: list[int] = []
    for j in range(k - 1, a, -1):
        if len(back.raw) < cfg.min_kept or track(ctx, back, history[j - k], history[j - k - 1],
                                                       ref) < cfg.min_kept:
            break
        assert back.ref_from_undistorted is not None
        if j == k - 1 and disagreement(ctx, ref, hs[j], back.ref_from_undistorted) < cfg.settle_min_px:
            break
        share = (j - a) ** 2 / ((j - a) ** 2 + (k - j) ** 2)
        here = (1 - share) * region_seen(ref, hs[j]) + share * region_seen(ref, back.ref_from_undistorted)
        before, hs[j] = hs[j].copy(), from_corners(here, ref.region)
        moved.append(j)
    if moved and moved[-1] > a + 1:  # followed back part of the way: slide the rest alike
        m = moved[-1]
        slid = apply(hs[m] @ np.linalg.inv(before), ref.region)
        for j in range(a + 1, m):
            share = (j - a) / (m - a)
            h = from_corners(ref.region, (1 - share) * ref.region + share * slid) @ hs[j]
            hs[j] = h / h[2, 2]
            moved.append(j)
    return moved


def realign(ctx: Context, chunk: ChunkState, ref: PreparedReference, s: RefState, gray: NDArray[np.uint8],
            later: list[Array], step: int) -> bool:
    """Align the reference in a frame (``step`` frames before the newest) where tracking
    back failed, starting from where it is predicted: moved as the gaze moved (the eye
    keeps fixating the reference while the head turns) or as in the two later frames."""
    guesses: list[Array] = []
    g = chunk.gaze_history
    before, after = (g[-step - 1], g[-step]) if len(g) > step else (None, None)
    if before is not None and after is not None:
        shift = np.eye(3)
        shift[:2, 2] = after - before  # frame j -> frame j+1, by the gaze
        guesses.append(later[0] @ shift)
    extrapolated = extrapolate(later)
    if extrapolated is not None:
        guesses.append(extrapolated)
    for h in guesses:
        s.ref_from_undistorted = h / h[2, 2]
        if refine_blurred(ctx, ref, s, gray, later[0]):
            return True
    return False
