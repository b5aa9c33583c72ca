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

from gazemap.mapping.aoi import whole_image_aoi
from gazemap.mapping.engine import MapConfig, MappingResult, _assemble
from gazemap.recording import Recording
from gazemap.references import Reference
from gazemap.synth.score import true_homographies
from gazemap.tracking.anchor import LOST, REGISTERED


def floor_map(path: Path, rec: Recording, refs: list[Reference]) -> MappingResult:
    t_start = time.perf_counter()
    config = MapConfig()
    p = rec.camera.undistorted_camera_matrix(config.balance)
    true = true_homographies(path, p)
    n = rec.frame_count
    hs = {r.name: true[r.name][:n] for r in refs}
    status = {name: np.where(np.isfinite(h[:, 0, 0]), REGISTERED, LOST).astype(np.int8)
              for name, h in hs.items()}
    inliers = {name: s.astype(np.int32) for name, s in status.items()}
    occl = {r.name: np.full(len(rec.gaze), np.nan) for r in refs}
    aois = [whole_image_aoi(r.name, *r.size) for r in refs]
    und = rec.camera.undistorted_from_raw(rec.gaze.xy, p)
    result = _assemble(rec, refs, aois, config, (0, n), und, hs, status, inliers, occl)
    total = time.perf_counter() - t_start
    result.run.update({"method": "true homographies", "frames_per_second": n / total,
                       "timings": {"total_s": total}})
    return result
