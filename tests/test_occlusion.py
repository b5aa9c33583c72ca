"""The occlusion check: the frame around the gaze point compared with the reference."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gazemap.camera import CameraModel
from gazemap.mapping.occlusion import OcclusionConfig, ReferencePyramid, patch_scores


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A textured reference, and the frame showing it moved by (300, 150) px."""
    noise = np.random.default_rng(3).uniform(0, 255, (400, 600)).astype(np.float32)
    ref = np.clip(cv2.GaussianBlur(noise, (0, 0), 3.0) * 4 - 384, 0, 255).astype(np.uint8)
    frame_from_ref = np.array([[1.0, 0, 300], [0, 1.0, 150], [0, 0, 1]])
    gray = cv2.warpPerspective(ref, frame_from_ref, (1280, 720), borderValue=(90,))
    return ref, gray, np.linalg.inv(frame_from_ref)


@pytest.mark.parametrize("inner_share, inner_shift, score", [(0.0, 0.0, 0.520), (0.5, 0.0, 0.199),
                                                           (0.5, 0.0025, 0.290)])
def test_small_thing_in_front_of_the_gaze_point_is_caught_by_the_inner_patch(inner_share, inner_shift,
                                                                              score):
    """A flat disk of 10 px radius covers the gaze point; the compared patch is 32 px
    (2.5 % of 1280) to either side.  The whole patch still mostly shows the picture
    (correlation 0.52, above the 0.35 threshold); its inner half does not (0.20), nor with
    its frame patch 3.2 px off the reference's in any direction (0.29 at best).  A gaze
    point away from the disk matches exactly in every case."""
    ref, gray, ref_from_frame = _scene()
    cv2.circle(gray, (600, 350), 10, 200, -1)
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(inner_share=inner_share, inner_shift=inner_shift)
    gaze = np.array([[600.0, 350.0], [500.0, 300.0]])
    s = patch_scores(gray, ReferencePyramid(ref), ref_from_frame, camera,
                     camera.undistorted_camera_matrix(), gaze, config)
    assert (s[0] < config.threshold) == (inner_share > 0)
    assert s[0] == pytest.approx(score, abs=0.01)
    assert s[1] == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("inner_share, inner_shift, hidden", [(0.0, 0.0, 0), (0.5, 0.0, 15),
                                                            (0.5, 0.0025, 0)])
def test_slightly_misregistered_picture_is_not_taken_for_something_in_front(inner_share, inner_shift,
                                                                            hidden):
    """The reference's position is 4 px off at 200 gaze points on the picture.  The whole
    patch still matches everywhere; the inner patch alone would call 15 of them hidden;
    with its frame patch also tried 3.2 px off the reference's in each direction, none."""
    ref, gray, ref_from_frame = _scene()
    off = ref_from_frame @ np.array([[1, 0, 4.0], [0, 1, 0], [0, 0, 1]])
    rng = np.random.default_rng(1)
    gaze = np.column_stack([rng.uniform(350, 850, 200), rng.uniform(200, 500, 200)])
    camera = CameraModel.ideal(1280, 720)
    config = OcclusionConfig(inner_share=inner_share, inner_shift=inner_shift)
    s = patch_scores(gray, ReferencePyramid(ref), off, camera, camera.undistorted_camera_matrix(),
                     gaze, config)
    assert int(np.sum(s < config.threshold)) == hidden
