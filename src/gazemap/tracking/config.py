"""Every threshold of the default mapping method, in one place, with units and reasons.

Units, one per kind, named in each setting's docstring:

- lengths in the scene view (where a picture is, how large it looks, how far the view
  moves, how far a point may be off): **px@1280**, pixels of a view 1280 px wide, scaled
  by the video's width / 1280 (``Context.px``), so that a setting covers the same share
  of the view at every resolution;
- sizes of image filters on the image they run on (the Lucas-Kanade window, a blur's
  sigma, a crop's pixel count): **image px**;
- lengths on a reference: **reference px**;
- time: **frames**; grey levels 0-255; correlations -1..1; shares 0..1; counts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from ..errors import ConfigError

__all__ = ["TrackerConfig"]


@dataclass(frozen=True)
class TrackerConfig:
    """Every threshold of the default method's tracker (:mod:`gazemap.tracking.anchor`), each
    with its unit (see the module's docstring); the measurements behind the defaults are in
    docs/decisions.md ("The figures behind the tracker's defaults")."""

    # --- keypoints and matching -------------------------------------------------
    frame_features: int = 1500
    """SIFT keypoints detected per search image (count)."""
    reference_features: int = 4000
    """SIFT keypoints per reference image, computed once (count)."""
    reference_max_side: int = 1200
    """References larger than this are reduced for feature extraction (reference px)."""
    ratio: float = 0.8
    """Lowe's ratio test on RootSIFT distances (ratio)."""
    sift_contrast: float = 0.01
    """SIFT contrast threshold, for references and searches alike: a quarter of Lowe's 0.04,
    which keeps the keypoints of dark, flat and pale pictures (ratio)."""
    orb_features: int = 3000
    """ORB keypoints per frame for the fast whole-frame search (count)."""
    orb_reference_features: int = 3000
    """ORB keypoints per reference (count)."""
    orb_ratio: float = 0.8
    """Ratio test on ORB Hamming distances (ratio)."""
    gaze_window_px: float = 256.0
    """Side of the window around the gaze searched with SIFT (px@1280); the SIFT search
    around the gaze is the job's largest cost while a reference is out of view."""
    window_motion_px: float = 102.4
    """View motion that calls for a new SIFT search around the gaze (px@1280)."""
    window_change: float = 4.0
    """Mean grey-level change of the (quarter-size) view since the last SIFT search around
    the gaze that calls for a new one (grey levels); raising it (and ``search_change``)
    trades finding references again for speed."""
    window_max_interval: int = 30
    """Most frames between SIFT searches around the gaze (frames)."""
    region_sift_side: float = 420.0
    """A reference is registered in its expected region with SIFT on the region's crop
    reduced to at most this side squared (image px; less in views narrower than 1280 px),
    so that the cost does not grow with the picture's size in view."""
    region_pad: float = 0.15
    """That region: the reference's box where it is expected, widened by this share of
    its size on every side (share)."""
    whole_search: bool = True
    """Where the SIFT search around the gaze fails, look for the reference there as a whole
    picture (:func:`~gazemap.tracking.search.find_whole`): a template of it, smeared along
    the view's motion, then aligned densely.  For pictures of alike blobs (the ratio test
    rejects their keypoints) and views smeared by a turn."""
    whole_min_motion_px: float = 12.8
    """View motion since the previous frame from which that search is made (px@1280 per
    frame): in sharper views SIFT finds what it can, and the search is made only where it
    may find more.  From the same motion on, a followed reference whose tracked points
    run low is aligned in the smeared frame."""
    whole_window_px: float = 512.0
    """Side of the window around the gaze searched for the whole picture (px@1280); twice
    the SIFT window, so that a picture a third of the view wide fits."""
    whole_scale: float = 0.25
    """Scale of the window for that template search (ratio)."""
    whole_widths_px: tuple[float, float] = (64.0, 448.0)
    """Smallest and largest width of the picture looked for (px@1280)."""
    whole_sizes: int = 10
    """Template sizes tried between those widths, geometrically spaced (count)."""
    whole_min_score: float = 0.4
    """Smallest normalized correlation of the template for its place to be aligned (0..1,
    exclusive); the alignment's own correlation (``blur_min_correlation``) decides."""
    whole_candidates: int = 1
    """Best template places aligned, at most (count)."""
    whole_passes: int = 2
    """Alignments repeated after the first that holds, each from the last (count): one
    alignment from the template's rough place does not settle."""
    whole_max_shifted: float = 0.8
    """Highest share of its correlation that an alignment found that way may keep when the
    picture is shifted by a tenth of its size (share): a smeared, soft picture correlates
    almost as well a little off, and such finds are not pinned down."""
    # --- homography estimation and validation -----------------------------------
    ransac_px: float = 3.0
    """MAGSAC inlier threshold in the undistorted view (px@1280)."""
    min_inliers: int = 14
    """Fewest inlier matches for a registration to count (count)."""
    min_inlier_ratio: float = 0.2
    """Fewest inliers among ratio-test matches (share)."""
    min_side_px: float = 25.6
    """Smallest side of the projected reference (px@1280)."""
    max_anisotropy: float = 8.0
    """Largest ratio of the projected reference's opposite sides (ratio); views steeper
    than ~80 degrees give larger ratios and are not trusted."""
    # --- following between anchor frames ----------------------------------------
    anchor_interval: int = 10
    """Frames between re-registrations against the reference, the anchor frames (the
    thesis's m-frames) (frames)."""
    search_interval: int = 5
    """Fewest frames between searches for a reference that is not located, unless the frame
    has sharpened since the last one (frames); a reference found late is followed back
    (``backfill_frames``)."""
    sharpened_ratio: float = 1.5
    """A frame has sharpened (motion blur has passed) where its sharpness (the variance of
    the quarter-size view's Laplacian) is this many times that at the last search (ratio)."""
    lost_motion_px: float = 128.0
    """A reference lost while followed (someone stepped in front of it) is searched for
    with SIFT where it was, too, until the view has moved this far since (px@1280): a
    small picture that ORB misses in the whole frame is otherwise found again only once
    the gaze comes back to it."""
    search_max_interval: int = 15
    """Most frames between searches, even when the view has not changed (frames)."""
    search_motion_px: float = 38.4
    """View motion since the last failed search that calls for a new one (px@1280); a
    still view that showed nothing shows nothing new."""
    search_change: float = 4.0
    """Mean grey-level change of the (quarter-size) view since the last failed search
    that calls for a new one: someone walked away, a flash ended (grey levels)."""
    track_points: int = 160
    """Corners tracked per reference (count)."""
    corner_quality: float = 0.005
    """Weakest corner seeded for tracking, as a share of the strongest one's response
    (OpenCV's ``qualityLevel``; share): low, so that pale and smooth pictures get corners."""
    min_tracked: int = 24
    """Fewest surviving tracked points before re-registering at once (count)."""
    min_kept: int = 12
    """Fewest tracked points (homography inliers) that keep a reference located where its
    re-registration failed: a small picture half hidden by a person keeps that many
    (count)."""
    track_min_inlier_ratio: float = 0.5
    """Fewest inliers among the tracked points for their homography to hold (share)."""
    lk_window: int = 21
    """Lucas-Kanade window (image px)."""
    lk_levels: int = 4
    """Pyramid levels; 4 follows ~150 px of motion per frame (count)."""
    fb_max_px: float = 1.0
    """Largest forward-backward disagreement of a tracked point (image px)."""
    track_ransac_px: float = 2.0
    """Inlier threshold of homographies from tracked points (px@1280)."""
    backfill_frames: int = 30
    """Frames a newly found reference is tracked back through, where it was missed (frames)."""
    turn_min_motion_px: float = 44.8
    """A newly found reference followed back through frames the view turned into this
    fast is placed by the camera's turn between frames (the whole view's) where its own
    tracked points fail or disagree with that turn (px@1280 per frame): there a smear of
    a third of the motion (the shutter's share that ``blur_shares`` assumes) reaches most
    of a Lucas-Kanade window.  In slower views the picture's own points hold, and the
    turn, which misses the head's step and may follow people walking past, does worse."""
    turn_fallback_motion_px: float = 25.6
    """From this motion on the turn also places a reference followed back where nothing
    else holds (tracking, the aligned smeared frame, the blocks in view), instead of
    following back ending there (px@1280 per frame)."""
    turn_agree_px: float = 2.0
    """Farthest the reference's corners by its tracked points may be from where the turn
    puts them for the tracked points to stand (px@1280)."""
    turn_grid_px: float = 24.0
    """Spacing of the grid over the whole frame whose points give that turn (px@1280)."""
    turn_tol_px: float = 2.0
    """How far a grid point may be from where the turn puts it (px@1280)."""
    settle_back: bool = True
    """Where a registration after a fast turn finds a reference off where its tracked
    points put it, it is followed back, and the frames tracked since the previous
    registration are put between the two estimates, the nearer registration weighing
    more (:func:`~gazemap.tracking.backward.settle_back`)."""
    settle_min_motion_px: float = 38.4
    """Settled back only where the view moved this much in a frame since the previous
    registration (px@1280 per frame): a smear that points slide in.  In slower views a
    disagreement comes rather from someone in front, whom points followed back cling to."""
    settle_min_px: float = 1.0
    """Smallest disagreement of tracked and registered outline that is settled back
    (px@1280): below it, tracking was as good as a registration."""
    blur_shares: tuple[float, ...] = (0.33, 0.66)
    """Shares of the motion between frames tried as the length of the motion blur (the
    exposure as a share of the frame interval), wherever a smeared frame is compared with
    the reference: aligned to it (backfill, blocks, the whole-picture search) and in the
    occlusion check (:func:`~gazemap.mapping.occlusion.patch_scores`) (shares)."""
    min_smear_px: float = 2.0
    """Shorter smears are not applied to the warped reference or the template (image px)."""
    # --- alignments ---------------------------------------------------------------
    polish: bool | None = None
    """Follow each registration's corner alignment with a dense one (ECC) and seed the
    tracked points from it.  None: the mode's default (:meth:`settled`), on against a
    reference image, where every pixel pins a smooth or dark picture down better than its
    few corners; off against a keyframe, which carries the video's noise, compression and
    vignetting into the alignment."""
    snap: bool = True
    """Re-estimate each tracked frame's homography from its points aligned to the warped
    reference (:func:`~gazemap.tracking.snap.snap_points`; where ``snap_dense`` is off or
    fails), in keyframe mode as well."""
    snap_gaze_margin: float | None = 0.25
    """Where the tracker is given the gaze, a tracked frame is snapped (``snap``) only where
    its gaze point lies on the picture or within this share of the picture's size around
    it (share; None: every tracked frame).  The snap decides where a gaze sample falls on
    the picture and whether something hides it there; elsewhere the tracked homography
    keeps the picture located (and is what its ``homographies.csv`` gives for the frame)."""
    snap_dense: bool | None = None
    """Align each tracked frame densely (ECC, every pixel's intensity) from where its
    tracked points put the reference, before the corner snap, which is the fallback where
    the dense alignment fails (:func:`~gazemap.tracking.snap.snap_dense`).  None: the
    mode's default, as for ``polish`` and for the same reasons (:meth:`settled`)."""
    anchor_snap: bool = True
    """Align an anchor frame whose reference tracking still holds as a tracked frame is
    snapped, and seed its points from that (:func:`~gazemap.tracking.snap.snap_anchor`),
    where ``snap_dense`` is on; by its corners and their dense polish where that fails
    or is off."""
    dense_patience: int = 10
    """Dense snaps failed in a row (count) after which a reference's next
    ``dense_rest_frames`` tracked frames are snapped by their points alone: where the
    picture is not flat (a view with depth, through a window) or something stays in
    front of it, the dense alignment fails frame after frame, each time at the cost of a
    snap."""
    dense_rest_frames: int = 3
    """See ``dense_patience`` (count)."""
    snap_dense_iterations: int = 10
    """Most ECC iterations of that alignment (count): it starts within a pixel."""
    dense_iterations: int = 60
    """Most ECC iterations of the other dense alignments (count)."""
    dense_grid: int = 12
    """A dense alignment is carried into correspondences on a grid of this many points a
    side over the crop (count)."""
    snap_dense_flatten_px: float = 32.0
    """Both images are divided by their Gaussian blur of this sigma first (image px), so
    that the lens's vignetting, which shades a picture near the view's edge, does not pull
    the alignment."""
    snap_highpass_px: float = 4.0
    """Sigma of the Gaussian taken from both images before that alignment, so that shading
    across a picture does not pull its points (image px)."""
    dense_max_px: int = 131072
    """Most pixels a dense alignment (ECC) and the blur it divides by work on (count): a
    larger crop (a reference that fills the view, a high-resolution video) is aligned on
    the crop reduced to this many pixels, and the alignment carried back to full size, so
    that its cost stays bounded whatever the reference's size in view; smaller crops are
    aligned at full size, since any reduction costs precision."""
    dense_coarse_px: int = 32768
    """A dense alignment on more than twice this many pixels (count) is found first on the
    images reduced to this many, then refined at full working size by at most
    ``dense_fine_iterations``: an ECC iteration's cost grows with the pixels, and one
    started within a pixel of the answer needs few."""
    dense_fine_iterations: int = 3
    """Most ECC iterations at full working size after the reduced alignment (count)."""
    blur_min_correlation: float = 0.95
    """Smallest correlation of the frame with the warped reference for a dense alignment
    to count: a registration polished after its corners, a smeared frame in backfill, or
    where corners slide along edges (ECC's coefficient, -1..1)."""
    dense_probe_iterations: int = 15
    """A dense alignment that starts near the answer (a registration's polish, the dense
    fallback where corners slide; not a smeared frame's) allowed more iterations than this
    is first run for this many (count), and given up where its correlation is then below
    ``dense_probe_correlation``: where something in front keeps it from the answer, it
    would run all its iterations only to fail ``blur_min_correlation``."""
    dense_probe_correlation: float = 0.7
    """See ``dense_probe_iterations`` (ECC's coefficient, -1..1)."""
    min_crop_px: int = 24
    """Smallest side of the frame crop the reference is warped into (image px)."""
    view_erode_px: int = 7
    """The warped reference's mask is eroded by a square of this side, so that its border's
    interpolated pixels are not compared (image px)."""
    min_view_pixels: int = 400
    """Fewest pixels of the warped reference in view for it to be compared with the frame
    (count)."""
    # --- following by blocks ------------------------------------------------------
    coast: bool = True
    """Follow a reference whose tracked points ran out and that no alignment of the whole
    picture finds, by the blocks of it left in view (:func:`~gazemap.tracking.coast.coast`):
    a small picture half hidden by people while the view turns."""
    coast_block_px: float = 24.0
    """Side of the blocks matched (px@1280)."""
    coast_reach_px: float = 24.0
    """How far each block is looked for around where the view's motion puts it (px@1280)."""
    coast_min_texture: float = 6.0
    """Smallest spread of a block's grey levels for it to be matched (grey levels)."""
    coast_min_score: float = 0.75
    """Smallest correlation of a block at its place for it to count (-1..1)."""
    coast_agree_px: float = 2.0
    """Largest difference between the shifts of blocks that agree (px@1280)."""
    coast_min_blocks: int = 5
    """Fewest agreeing blocks that keep the reference located (count)."""
    coast_min_share: float = 0.1
    """Fewest agreeing blocks as a share of the blocks matched (share)."""
    coast_passes: int = 3
    """Block matchings made, each from the last one's result, for the reference to settle
    (count)."""
    coast_settled_px: float = 1.0
    """Largest move of a corner of the reference in the last block matching for it to
    count as settled (px@1280)."""
    coast_max_frames: int = 12
    """Most frames a reference is followed that way before it must be aligned again: each
    block matching starts where the last one left it, so errors the blocks cannot see (a
    soft picture along a smear) add up (frames)."""
    coast_affine_blocks: int = 12
    """Blocks that correlate (``coast_min_score``) from which the move they agree on is a
    similarity (RANSAC): the expected place's size and turn corrected too (count); fewer
    give a shift."""
    # --- work split -----------------------------------------------------------------
    chunk_frames: int = 150
    """Frames per independent work unit; each starts with a fresh search (frames).  The
    units are what the job's threads share out: 150 (5 s at 30 frames/s) lets two cores
    share a 10-s clip; the fresh searches and the look ahead cost less than the second
    core gives, on long recordings too."""
    chunk_least_frames: int = 20
    """A recording of fewer than two ``chunk_frames`` is split into two chunks of half
    its length where those are at least this long (frames): so that two threads share a
    short recording too, where a chunk's fresh search costs less than the second core
    gives.  Chunk sizes depend on the recording's length, never on the threads, so that
    results do not either (:meth:`chunk_size`)."""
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
        if not 0 < self.ratio < 1:
            raise ConfigError("ratio must lie in (0, 1)")

    def chunk_size(self, frame_count: int) -> int:
        """Frames per chunk of a recording of ``frame_count`` frames: ``chunk_frames``, or
        half the recording, rounded up, where that is shorter and at least
        ``chunk_least_frames`` (frames)."""
        half = -(-frame_count // 2)
        return half if self.chunk_least_frames <= half < self.chunk_frames else self.chunk_frames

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
