"""Every threshold of the default mapping method, in one place, with units and reasons."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from ..errors import ConfigError

__all__ = ["TrackerConfig"]


@dataclass(frozen=True)
class TrackerConfig:
    # --- keypoints and matching -------------------------------------------------
    """Every threshold of the default method's tracker (:mod:`gazemap.tracking.anchor`), each
    with its unit."""
    frame_features: int = 1500
    """SIFT keypoints detected per search image (count)."""
    reference_features: int = 4000
    """SIFT keypoints per reference image, computed once (count)."""
    reference_max_side: int = 1200
    """References larger than this are reduced for feature extraction (px)."""
    search_scale: float = 0.5
    """Scale of the frame for whole-frame searches; SIFT at 640x360 costs a quarter (ratio)."""
    ratio: float = 0.8
    """Lowe's ratio test on RootSIFT distances (ratio)."""
    sift_contrast: float = 0.01
    """SIFT contrast threshold, for references and searches alike; a quarter of Lowe's
    0.04 keeps dark, flat and pale paintings: at 0.02 the walk_back scene's pale moon gave
    95 keypoints and a window around the gaze on it 5-50, too few to register it at 48
    degrees (seed 2 located 91.8 %, 98.0 % at 0.01) (ratio)."""
    orb_features: int = 3000
    """ORB keypoints per frame for the fast whole-frame search (count); 2000 made the walk
    a quarter faster but lost the held-aside fast clip 2.5 % of its located samples."""
    orb_reference_features: int = 3000
    """ORB keypoints per reference (count)."""
    orb_ratio: float = 0.8
    """Ratio test on ORB Hamming distances (ratio)."""
    gaze_window: float = 0.2
    """Side of the window around the gaze searched with SIFT, as share of the width (share);
    0.35 found no more in the synthetic scenes and cost a third of the one-reference speed
    (the SIFT search around the gaze is the job's largest cost while a reference is out of
    view)."""
    window_motion: float = 0.08
    """View motion that calls for a new SIFT search around the gaze (share of the width)."""
    window_change: float = 4.0
    """Mean grey-level change of the (quarter-size) view since the last SIFT search around
    the gaze that calls for a new one (grey levels).  Raising it (and ``search_change``)
    trades finding references again for speed: 6 and 8 gave 91 instead of 67 frames/s
    with one reference but lost the walk scene 5 % of its located samples."""
    window_max_interval: int = 30
    """Most frames between SIFT searches around the gaze (frames)."""
    whole_search: bool = True
    """Where the SIFT search around the gaze fails, look for the reference there as a whole
    picture (:func:`~gazemap.tracking.search.find_whole`): a template of it, smeared along the view's
    motion, then aligned densely.  For pictures of alike blobs (the ratio test rejects
    their keypoints) and views smeared by a turn."""
    whole_min_motion: float = 0.01
    """View motion since the previous frame from which that search is made (share of the
    width per frame): in sharper views SIFT finds what it can, and the search (~14 ms per
    reference) is made only where it may find more.  From the same motion on, a followed
    reference whose tracked points run low is aligned in the smeared frame."""
    whole_window: float = 0.4
    """Side of the window around the gaze searched for the whole picture (share of the
    width); twice the SIFT window, so that a picture a third of the view wide fits."""
    whole_scale: float = 0.25
    """Scale of the window for that template search (ratio); at half size it found seed-4
    calm's coins in the same frames and cost 6 ms more per search."""
    whole_widths: tuple[float, float] = (0.05, 0.35)
    """Smallest and largest width of the picture looked for (share of the frame width)."""
    whole_sizes: int = 10
    """Template sizes tried between those widths, geometrically spaced (count)."""
    whole_min_score: float = 0.4
    """Smallest normalized correlation of the template for its place to be aligned (0..1,
    exclusive); the alignment's own correlation (``blur_min_correlation``) decides."""
    whole_candidates: int = 1
    """Best template places aligned, at most (count); three, with the template at half
    size, took the one-reference job on the speed clip from 126 to 108 frames/s."""
    whole_passes: int = 2
    """Alignments repeated after the first that holds, each from the last (count); from the
    template's rough place one alignment settled 0.5-1.9 % of the width off, two more
    0.5 %."""
    whole_max_shifted: float = 0.8
    """Highest share of its correlation that an alignment found that way may keep when the
    picture is shifted by a tenth of its size (share): a smeared, soft picture correlates
    almost as well a little off, and such finds were 1-4 % of the width off (fast and
    walk_back scenes, seed 1), where the pinned-down ones were within 0.3 %."""
    # --- homography estimation and validation -----------------------------------
    ransac_px: float = 3.0
    """MAGSAC inlier threshold in undistorted frame pixels at 1280 px width (px)."""
    min_inliers: int = 14
    """Fewest inlier matches for a registration to count (count)."""
    min_inlier_ratio: float = 0.2
    """Fewest inliers among ratio-test matches (share)."""
    min_scale: float = 0.02
    """Smallest side of the projected reference as share of the frame width (share)."""
    max_anisotropy: float = 8.0
    """Largest ratio of the projected reference's opposite sides (ratio); views steeper
    than ~80 degrees give larger ratios and are not trusted."""
    # --- tracking between anchor frames -----------------------------------------
    anchor_interval: int = 10
    """Frames between re-registrations against the reference (the thesis's m-frames)."""
    search_interval: int = 5
    """Fewest frames between searches for a reference that is not located, unless the frame
    has sharpened since the last one (frames).  A reference found late is followed back
    (``backfill_frames``); 5 instead of 3, with the search at once when motion blur has
    passed, located as much on the synthetic scenes and the one-reference job ran ~40 %
    faster."""
    lost_motion: float = 0.1
    """A reference lost while followed (someone stepped in front of it) is searched for
    with SIFT where it was, too, until the view has moved this far since (share of the
    width): a small picture that ORB misses in the whole frame was otherwise found again
    only once the gaze came back to it (seed-4 crowd's coffee, lost 100 frames in full
    view) (share)."""
    search_max_interval: int = 15
    """Most frames between searches, even when the view has not changed (frames)."""
    search_motion: float = 0.03
    """View motion since the last failed search that calls for a new one, as share of
    the frame width (share); a still view that showed nothing shows nothing new."""
    search_change: float = 4.0
    """Mean grey-level change of the (quarter-size) view since the last failed search
    that calls for a new one: someone walked away, a flash ended (grey levels)."""
    track_points: int = 160
    """Corners tracked per reference (count)."""
    min_tracked: int = 24
    """Fewest surviving tracked points before re-registering at once (count)."""
    min_kept: int = 12
    """Fewest tracked points (homography inliers) that keep a reference located where its
    re-registration failed: a small picture half hidden by a person keeps that many
    (count)."""
    lk_window: int = 21
    """Lucas-Kanade window (px)."""
    lk_levels: int = 4
    """Pyramid levels; 4 follows ~150 px of motion per frame (count)."""
    fb_max_px: float = 1.0
    """Largest forward-backward disagreement of a tracked point (px)."""
    track_ransac_px: float = 2.0
    """Inlier threshold of homographies from tracked points (undistorted px at 1280)."""
    backfill_frames: int = 30
    """Frames a newly found reference is tracked back through, where it was missed (frames)."""
    turn_min_motion: float = 0.035
    """A newly found reference followed back through frames the view turned into this
    fast is placed by the camera's turn between frames (the whole view's) where its own
    tracked points fail or disagree with that turn (share of the width per frame).  At
    45 px a frame (at 1280) a smear of a third of the motion (the shutter's share that
    ``blur_shares`` assumes) reaches 15 px, most of a Lucas-Kanade window.  In slower
    views the picture's own points hold, and the turn, which misses the head's step,
    may follow people walking past and errs by a share of a small picture's width a
    frame, did worse where they held (at 0.02: held-aside seed-7 crowd p95 0.333 ->
    0.384 %, a small picture followed on its few points while people passed)."""
    turn_fallback_motion: float = 0.02
    """From this motion on the turn also places a reference followed back where nothing
    else holds (tracking, the aligned smeared frame, the blocks in view), instead of
    following back ending there (share of the width per frame)."""
    turn_agree_px: float = 2.0
    """Farthest the reference's corners by its tracked points may be from where the turn
    puts them for the tracked points to stand (undistorted px at 1280)."""
    turn_grid: float = 24.0
    """Spacing of the grid over the whole frame whose points give that turn (px at 1280)."""
    turn_tol_px: float = 2.0
    """How far a grid point may be from where the turn puts it (undistorted px at 1280)."""
    settle_back: bool = True
    """Where a registration after a fast turn finds a reference off where its tracked
    points put it, it is followed back, and the frames tracked since the previous
    registration are put between the two estimates, the nearer registration weighing
    more (:func:`~gazemap.tracking.backward.settle_back`)."""
    settle_min_motion: float = 0.03
    """Settled back only where the view moved this much in a frame since the previous
    registration (share of the width per frame): a smear that points slide in.  In slower views a
    disagreement comes rather from someone in front, whom points followed back cling to
    (seed-7 crowd: p95 0.48 -> 0.67 % of the width when settled back there too) (share)."""
    settle_min_px: float = 1.0
    """Smallest disagreement of tracked and registered outline that is settled back
    (undistorted px at 1280): below it, tracking was as good as a registration."""
    blur_shares: tuple[float, ...] = (0.33, 0.66)
    """Shares of the motion between frames tried as the length of the motion blur when a
    smeared frame is aligned to the reference in backfill (exposure / frame interval)."""
    polish: bool | None = None
    """Follow each registration's corner alignment with a dense one (ECC) and seed the
    tracked points from it.  None: the mode's default (:meth:`settled`), on against a
    reference image, where every pixel pins a smooth or dark picture down better than its
    few corners; off against a keyframe, which carries the video's noise, compression and
    vignetting into the alignment (the reasons and figures: docs/decisions.md)."""
    snap: bool = True
    """Re-estimate each tracked frame's homography from its points aligned to the warped
    reference (:func:`~gazemap.tracking.snap.snap_points`; where ``snap_dense`` is off
    or fails): walk median 0.053 -> 0.039 %, p95 0.42 ->
    0.33 %; fast median 0.050 -> 0.041 % (seed 1; every held-aside clip's median fell too).
    On in keyframe mode as well (with the anchor frames' alignment: crowd median 0.073 ->
    0.056 %, walk p95 0.41 -> 0.47 %)."""
    snap_dense: bool | None = None
    """Align each tracked frame densely (ECC, every pixel's intensity) from where its
    tracked points put the reference, before the corner snap, which is the fallback where
    the dense alignment fails (:func:`~gazemap.tracking.snap.snap_dense`).  None: the
    mode's default, as for ``polish`` and for the same reasons (:meth:`settled`)."""
    snap_dense_iterations: int = 10
    """Most ECC iterations of that alignment (count): it starts within a pixel, and 2, 5,
    10 or 60 left the walk's retina alike (measured unflattened)."""
    snap_dense_flatten_px: float = 32.0
    """Both images are divided by their Gaussian blur of this sigma first (px), so that the
    lens's vignetting, which shades a picture near the view's edge, does not pull the
    alignment (a test's smooth picture 0.23-0.26 frame px off without, 0.06-0.07 with)."""
    snap_highpass_px: float = 4.0
    """Sigma of the Gaussian taken from both images before that alignment, so that shading
    across a picture does not pull its points (px); without it the fast scene's p95 rose
    0.35 -> 0.38 % (2 and 8 px did as well as 4)."""
    dense_max_px: int = 131072
    """Most pixels a dense alignment (ECC) and the blur it divides by work on (count): a
    larger crop (a reference that fills the view, a high-resolution video) is aligned on
    the crop reduced to this many pixels, and the alignment carried back to full size, so
    that its cost stays bounded whatever the reference's size in view (ECC takes about a
    microsecond per pixel and iteration here).  The synthetic gallery's crops at 1280x720
    hold at most 64k pixels and are aligned at full size; even a slight reduction costs
    precision (a smooth picture's polish 0.023 -> 0.031 frame px at 0.98 of its size)."""
    blur_min_correlation: float = 0.95
    """Smallest correlation of the frame with the warped reference for a dense alignment
    to count: a registration polished after its corners, a smeared frame in backfill, or
    where corners slide along edges (ECC's coefficient, -1..1)."""
    coast: bool = True
    """Follow a reference whose tracked points ran out and that no alignment of the whole
    picture finds, by the blocks of it left in view (:func:`~gazemap.tracking.coast.coast`): a
    small picture half hidden by people while the view turns."""
    coast_block_px: float = 24.0
    """Side of the blocks matched (px at 1280 px width)."""
    coast_reach_px: float = 24.0
    """How far each block is looked for around where the view's motion puts it (px at
    1280 px width)."""
    coast_min_texture: float = 6.0
    """Smallest spread of a block's grey levels for it to be matched (grey levels)."""
    coast_min_score: float = 0.75
    """Smallest correlation of a block at its place for it to count (-1..1)."""
    coast_agree_px: float = 2.0
    """Largest difference between the shifts of blocks that agree (px)."""
    coast_min_blocks: int = 5
    """Fewest agreeing blocks that keep the reference located (count)."""
    coast_min_share: float = 0.1
    """Fewest agreeing blocks as a share of the blocks matched (share)."""
    coast_passes: int = 3
    """Block matchings made, each from the last one's result, for the reference to settle
    (count)."""
    coast_settled_px: float = 1.0
    """Largest move of a corner of the reference in the last block matching for it to
    count as settled (px)."""
    coast_max_frames: int = 12
    """Most frames a reference is followed that way before it must be aligned again: each
    block matching starts where the last one left it, so errors the blocks cannot see (a
    soft picture along a smear) add up (frames)."""
    coast_affine_blocks: int = 12
    """Blocks that correlate (``coast_min_score``) from which the move they agree on is a
    similarity (RANSAC): the expected place's size and turn corrected too (count); fewer
    give a shift."""
    # --- work split -----------------------------------------------------------------
    chunk_frames: int = 300
    """Frames per independent work unit; each starts with a fresh search (frames)."""
    chunk_lookahead: int = 15
    """Frames past a chunk's end searched for references lost at its end, to follow them
    back into the chunk when found (frames)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or f.name == "whole_passes":
                continue
            if isinstance(value, tuple) and any(v <= 0 for v in value):
                raise ConfigError(f"tracker setting {f.name} must be positive, got {value}")
            if isinstance(value, int | float) and value <= 0:
                raise ConfigError(f"tracker setting {f.name} must be positive, got {value}")
        if self.whole_passes < 0 or not 0 < self.whole_min_score < 1:
            raise ConfigError("whole_passes must be >= 0 and whole_min_score in (0, 1)")
        if not 0 < self.ratio < 1 or not 0 < self.search_scale <= 1:
            raise ConfigError("ratio and search_scale must lie in (0, 1]")

    def settled(self, keyframe: bool) -> TrackerConfig:
        """These settings with those left to the mode (None) set: the dense alignments
        (``polish``, ``snap_dense``) on against reference images, off against a keyframe.
        A value given is kept in either mode."""
        dense = not keyframe
        return replace(self, polish=dense if self.polish is None else self.polish,
                       snap_dense=dense if self.snap_dense is None else self.snap_dense)

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain values (for ``run.json`` and cache keys)."""
        return asdict(self)
