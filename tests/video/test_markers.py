"""ArUco detection and the homographies fitted to it: synthetic images with known corners,
synthetic detections with outliers and camera motion, and the simulated capture."""

import cv2
import numpy as np

from pocketrefl.capture.frames import open_frames
from pocketrefl.capture.markers import (
    OUTLIER_PX,
    Detections,
    MarkerLayout,
    MarkerSpec,
    detect_in_image,
    detect_markers,
    fit_markers,
    marker_layout,
)
from pocketrefl.capture.spec import load_capture
from pocketrefl.chart import load_chart
from pocketrefl.simulate.markers import example_layout
from pocketrefl.simulate.scene import fallback_chart

DICT = "DICT_4X4_50"


def _shift(dx):
    return np.array([[1.0, 0, dx], [0, 1, dx], [0, 0, 1]])


def _apply(H, pts):
    p = np.c_[pts, np.ones(len(pts))] @ H.T
    return p[:, :2] / p[:, 2:]


def _synthetic(shape, markers, k=8):
    """A white image with markers drawn in; ``markers``: (id, H) with H mapping the marker's
    unit square to image positions (pixel-corner convention). Drawn on a ``k`` times finer
    canvas and box-averaged down (antialiased edges). Returns the image and the true corners."""
    big = (shape[0] * k, shape[1] * k)
    img = np.full(big, 235.0, np.float32)
    S = 120
    unit = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    truth = {}
    for mid, H in markers:
        mark = cv2.aruco.generateImageMarker(d, mid, S, borderBits=1).astype(np.float32)
        # marker pixel corners -> fine-canvas pixel corners, in OpenCV's pixel-centre convention
        Hs = np.diag([k, k, 1.0]) @ H @ np.diag([1 / S, 1 / S, 1])
        M = _shift(-0.5) @ Hs @ _shift(0.5)
        warped = cv2.warpPerspective(mark, M, big[::-1], flags=cv2.INTER_NEAREST)
        mask = cv2.warpPerspective(
            np.ones((S, S), np.float32), M, big[::-1], flags=cv2.INTER_NEAREST
        )
        img = img * (1 - mask) + warped * mask
        truth[mid] = _apply(H, unit)
    small = cv2.resize(img, shape[::-1], interpolation=cv2.INTER_AREA)
    return np.repeat(np.rint(small).astype(np.uint8)[:, :, None], 3, axis=2), truth


def _square(x, y, s, skew=0.0):
    """Unit square -> an image quadrilateral with a mild perspective."""
    src = np.float32([[0, 0], [1, 0], [1, 1], [0, 1]])
    dst = np.float32([[x, y], [x + s, y + skew], [x + s * 1.05, y + s], [x - skew, y + s * 0.95]])
    return cv2.getPerspectiveTransform(src, dst).astype(np.float64)


def test_detect_in_image_finds_corners_to_a_fraction_of_a_pixel():
    img, truth = _synthetic(
        (240, 360), [(3, _square(40.3, 50.7, 60, 4)), (9, _square(200, 90, 80))]
    )
    found = detect_in_image(img, [DICT])
    assert set(found) == {3, 9}
    for mid, (c, mirrored) in found.items():
        assert not mirrored
        assert np.abs(c - truth[mid]).max() < 0.25, (mid, c - truth[mid])


def test_a_mirrored_view_is_found_with_corners_in_printed_order():
    img, truth = _synthetic((240, 360), [(5, _square(60, 60, 70, 3))])
    flipped = np.ascontiguousarray(img[:, ::-1])
    found = detect_in_image(flipped, [DICT])
    c, mirrored = found[5]
    assert mirrored
    expect = truth[5].copy()
    expect[:, 0] = 360 - expect[:, 0]  # the same printed corners, seen through a mirror
    assert np.abs(c - expect).max() < 0.25


def _layout():
    sq = lambda x, y, s: np.array([[x, y], [x + s, y], [x + s, y + s], [x, y + s]], float)
    ms = [
        MarkerSpec(i, DICT, "chart", sq(x, y, 10))
        for i, (x, y) in enumerate([(0, 0), (70, 0), (70, 50), (0, 50)])
    ]
    ms += [
        MarkerSpec(4 + i, DICT, "target", sq(x, y, 12))
        for i, (x, y) in enumerate([(0, -15), (44, -15), (88, -15), (88, 103), (44, 103), (0, 103)])
    ]
    return MarkerLayout(ms, np.array([100.0, 100.0]))


HC = np.array([[-1.1, 0.05, 180.0], [0.02, 0.8, 40.0], [1e-5, 2e-4, 1.0]])
HT = np.array([[-0.9, 0.03, 400.0], [0.01, 0.7, 30.0], [2e-5, 1.5e-4, 1.0]])


def _detections(layout, n=12, noise=0.05, seed=0, edit=None):
    rng = np.random.default_rng(seed)
    found = {}
    for f in range(n):
        found[f] = {}
        for m in layout.markers:
            H = HC if m.surface == "chart" else HT
            c = _apply(H, m.corners_mm) + rng.normal(0, noise, (4, 2))
            if edit is not None:
                c = edit(f, m.id, c)
            found[f][m.id] = (c, False)
    return Detections(list(range(n)), found, (360, 640))


def test_fit_recovers_the_homographies_and_drops_outlier_frames():
    lay = _layout()

    def outlier(f, mid, c):  # frame 4 misplaces marker 2 by 6 px
        return c + 6.0 if (f, mid) == (4, 2) else c

    fit = fit_markers(_detections(lay, edit=outlier), lay, (80, 60), (100, 100))
    assert fit.found == list(range(10)) and fit.missing == [] and not fit.moved
    true_c = _apply(HC, np.array([[0, 0], [80, 0], [80, 60], [0, 60]], float))
    true_t = _apply(HT, np.array([[0, 0], [100, 0], [100, 100], [0, 100]], float))
    # 12 frames of 0.05 px noise: the average is good to ~0.05 / sqrt(12) per corner
    assert np.abs(fit.chart_corners_px - true_c).max() < 0.05
    assert np.abs(fit.target_corners_px - true_t).max() < 0.05
    assert np.abs(fit.corners[2] - _apply(HC, lay.markers[2].corners_mm)).max() < 0.06


def test_a_misplaced_marker_is_rejected_by_ransac():
    # 6 markers on the target card: with 4 a misplaced one would fit some homography exactly
    lay = _layout()
    fit = fit_markers(
        _detections(lay, edit=lambda f, mid, c: c + [8.0, 0] if mid == 5 else c),
        lay,
        (80, 60),
        (100, 100),
    )
    assert fit.rejected == [5]
    true_t = _apply(HT, np.array([[0, 0], [100, 0], [100, 100], [0, 100]], float))
    assert np.abs(fit.target_corners_px - true_t).max() < 0.1


def test_camera_motion_is_detected():
    lay = _layout()
    still = fit_markers(_detections(lay), lay, (80, 60), (100, 100))
    moved = fit_markers(
        _detections(lay, edit=lambda f, mid, c: c + [3.0, 1.0] if f >= 6 else c),
        lay,
        (80, 60),
        (100, 100),
    )
    assert not still.moved and moved.moved
    assert np.nanmax(moved.drift_px) > 1.5 > OUTLIER_PX - 0.5 > np.nanmax(still.drift_px)


def test_markers_missing_from_most_frames_are_missing():
    lay = _layout()
    det = _detections(lay)
    for f in det.frames[1:]:
        del det.found[f][6]
    fit = fit_markers(det, lay, (80, 60), (100, 100))
    assert fit.missing == [6] and 6 not in fit.corners


def test_the_layout_is_read_from_the_chart_fields():
    chart = example_layout(fallback_chart(), (100.0, 80.0))
    lay = marker_layout(chart)
    assert [m.surface for m in lay.markers] == ["chart"] * 4 + ["target"] * 4
    np.testing.assert_array_equal(lay.window_mm, [100.0, 80.0])
    d = chart.to_dict()
    np.testing.assert_array_equal(
        lay.markers[5].corners_mm, d["target_card"]["markers"][1]["corners_mm"]
    )
    assert marker_layout(fallback_chart()).markers == []


def test_simulated_markers_give_the_true_corners(marker_capture):
    # PNG frames here; the H.264 video is checked in test_autodetect.py
    cap = load_capture(marker_capture / "capture.json")
    chart = load_chart(cap.chart_spec)
    lay = marker_layout(chart)
    src = open_frames(cap)
    fit = fit_markers(detect_markers(src, lay, n_frames=20), lay, chart.size_mm, lay.window_mm)
    assert fit.missing == [] and fit.mirrored and not fit.moved
    # the simulator's corners are the projections of the true ones (capture.json); at 320 x 180
    # the markers' cells span ~3 px
    assert np.abs(fit.chart_corners_px - cap.chart_corners_px).max() < 0.6
    assert np.abs(fit.target_corners_px - cap.target_corners_px).max() < 0.6
