"""estimate_camera on a small simulated capture (ground truth read here only) and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError
from pocketrefl.capture.geometry import apply_homography
from pocketrefl.geometry import Camera, estimate_camera


def test_camera_matches_ground_truth(small_capture):
    cam = estimate_camera(small_capture.samples, small_capture.chart)
    assert isinstance(cam, Camera)
    gt = small_capture.camera_gt
    assert cam.focal_px == pytest.approx(gt["focal_px"], rel=0.01)
    np.testing.assert_allclose(cam.eye, gt["eye_mm"], atol=3.0)
    np.testing.assert_allclose(cam.R, gt["R_world_to_camera"], atol=0.01)
    origin = small_capture.scene_gt["chart_origin_world_mm"]
    np.testing.assert_allclose(cam.chart_to_world([[0.0, 0.0]])[0], origin[:2], atol=1.0)
    np.testing.assert_allclose(cam.chart_R2, np.eye(2), atol=1e-3)
    assert cam.chart_fit_rms_mm < 0.5
    H, W = small_capture.samples.image_shape
    np.testing.assert_allclose(cam.principal_px, [W / 2, H / 2])


def test_camera_projection_round_trip(small_capture):
    s = small_capture.samples
    cam = estimate_camera(s, small_capture.chart)
    W, H = s.size_mm
    corners_mm = np.array([[0.0, 0.0], [W, 0.0], [W, H], [0.0, H], [W / 3, H / 4]])
    px = apply_homography(s.target_homography, corners_mm)
    world = cam.target_to_world(corners_mm)
    np.testing.assert_allclose(world[0], [-W / 2, -H / 2])
    # the homography and the camera agree on where the target lies (to a small fraction of a px)
    np.testing.assert_allclose(cam.project(world), px, atol=0.05)
    np.testing.assert_allclose(cam.backproject(px), world, atol=1e-6 * max(W, H) + 0.05)
    Xw = np.c_[world, np.zeros(len(world))]
    np.testing.assert_allclose(cam.project(Xw), cam.project(world))


def test_texel_points_convention(small_capture):
    cam = estimate_camera(small_capture.samples, small_capture.chart)
    W, H = cam.size_mm
    full = cam.texel_points((4, 8))
    assert full.shape == (4, 8, 2)
    # texel (r, c) centre: x_mm = (c + 0.5) W / Rx, y_mm = (r + 0.5) H / Ry (conventions.md)
    np.testing.assert_allclose(full[0, 0], [W / 16 - W / 2, H / 8 - H / 2])
    np.testing.assert_allclose(full[3, 7], [W / 2 - W / 16, H / 2 - H / 8])
    sub = cam.texel_points(8, rows=[1, 5], cols=[0, 2, 7])
    assert sub.shape == (2, 3, 2)
    np.testing.assert_allclose(sub, cam.texel_points(8)[np.ix_([1, 5], [0, 2, 7])])


def test_fronto_parallel_view_is_rejected(small_capture):
    s = small_capture.samples
    H_img, W_img = s.image_shape
    # a camera looking straight down: every f explains this homography
    Hf = np.array([[3.0, 0.0, W_img / 2 - 150.0], [0.0, 3.0, H_img / 2 - 150.0], [0.0, 0.0, 1.0]])
    bad = dataclasses.replace(s, target_homography=Hf)
    with pytest.raises(InputError, match="focal length cannot be recovered"):
        estimate_camera(bad, small_capture.chart)


def test_singular_homography_is_rejected(small_capture):
    bad = dataclasses.replace(small_capture.samples, chart_homography=np.zeros((3, 3)))
    with pytest.raises(InputError, match="chart homography"):
        estimate_camera(bad, small_capture.chart)
