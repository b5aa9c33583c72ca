"""What frames alone allow: a mapping whose every frame has its true homography.

Each painting's true ``ref_from_undistorted`` at every frame of a synthetic recording
(:func:`gazemap.synth.score.true_homographies`: a registration without error) is passed
through gazemap's own mapping of each gaze sample by the frames around its time.  What
error is left comes from the head moving between frames; the drift ratio left says how
much of a clip's ratio is the clip's, not the registration's.  No occlusion check: on
scenes with people in front its AOI hits land on them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from naive import mapped_from_frames

from gazemap.mapping.config import MapConfig
from gazemap.mapping.result import MappingResult
from gazemap.recording import Recording
from gazemap.references import Reference
from gazemap.synth.score import true_homographies
from gazemap.tracking.anchor import LOST, REGISTERED


def floor_map(path: Path, rec: Recording, refs: list[Reference]) -> MappingResult:
    t_start = time.perf_counter()
    p = rec.camera.undistorted_camera_matrix(MapConfig().balance)
    true = true_homographies(path, p)
    hs = {r.name: true[r.name][:rec.frame_count] for r in refs}
    status = {name: np.where(np.isfinite(h[:, 0, 0]), REGISTERED, LOST).astype(np.int8)
              for name, h in hs.items()}
    inliers = {name: s.astype(np.int32) for name, s in status.items()}  # where pictures overlap, any
    return mapped_from_frames(rec, refs, p, hs, status, inliers, "true homographies", t_start)
