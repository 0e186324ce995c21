"""Stereo calibration, triangulation and 3-D tracking, on MuJoCo renders of a stereo pair.

Measured on this scene (8 mm baseline, 0.12 m, 644 x 482, f = 582 px, spheres of 1.5 and
1.8 mm; 20 moving pairs, 6 markers): clean renders mean 0.058 mm / worst 0.161 mm from the
exact positions; with Gaussian pixel noise sigma 10, brightness 0.7-1.3 and a 5 x 5 blur,
mean 0.11-0.12 mm / worst 0.33-0.49 mm over two noise seeds (raw triangulations: 0.12-0.13 /
0.38-0.45 mm). Depth carries most of it: a disparity error of 0.1 px is 0.3 mm of depth here.
The perturbed bounds below leave about 2x room over those figures.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tissuerl.vision import (
    CalibrationError,
    ImageFormatError,
    StereoCalibration,
    StereoConfig,
    StereoTracker,
    TrackerConfig,
    project,
    triangulate,
)
from tissuerl.vision.synthetic import corrupt

from .stereo_scene import AREA_SCALE, HEIGHT, ROBOT_M, TISSUE_M, WIDTH, StereoScene

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

CLEAN_MEAN_MM, CLEAN_WORST_MM = 0.5, 0.5
NOISY_MEAN_MM, NOISY_WORST_MM = 0.25, 1.0


@pytest.fixture(scope="module")
def scene():
    s = StereoScene()
    yield s
    s.close()


def _config(**kwargs) -> StereoConfig:
    return StereoConfig(tracker=TrackerConfig.for_counts(area_scale=AREA_SCALE), **kwargs)


def _motion(k: int) -> tuple[np.ndarray, np.ndarray]:
    """World positions at frame k, metres: the tissue drifts and the wrists move in 3-D, never
    in front of a tissue point (a wrist half hiding one shifts its centroid differently in
    the two views: 4 mm of error at this baseline, which no filter can see)."""
    tissue = TISSUE_M + np.array([0.0004, 0.0003, 0.0]) * k
    robot = ROBOT_M + np.array([[0.0008, -0.0006, 0.0004], [0.0003, -0.0005, -0.0003]]) * k
    return tissue, robot


def _errors(scene, obs, tissue_m, robot_m) -> np.ndarray:
    exact = np.concatenate([scene.to_left_mm(tissue_m), scene.to_left_mm(robot_m)])
    est = np.concatenate([obs.tissue_mm, obs.robot_mm])
    return np.linalg.norm(est - exact, axis=1)


def _expected(scene, tissue_m, robot_m) -> dict[str, np.ndarray]:
    return {"tissue": scene.to_left_mm(tissue_m), "robot": scene.to_left_mm(robot_m)}


# -- calibration -------------------------------------------------------------------------
def test_calibration_from_mujoco_poses_is_the_parallel_pair(scene):
    cal = scene.calibration
    np.testing.assert_allclose(cal.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cal.T, [-8.0, 0.0, 0.0], atol=1e-9)  # right camera at +x
    assert cal.image_size == (WIDTH, HEIGHT) and cal.baseline_mm == pytest.approx(8.0)
    np.testing.assert_allclose(cal.P_left[:, :3], cal.K_left)
    np.testing.assert_allclose(cal.P_right, cal.K_right @ np.hstack([cal.R, cal.T[:, None]]))


def test_opencv_conversion_matches_mujocos_own_projection(scene):
    world = np.concatenate([TISSUE_M, ROBOT_M])
    mm = scene.to_left_mm(world)
    assert (mm[:, 2] > 0).all()  # in front of the left camera: OpenCV's z forward
    for view in ("left", "right"):
        np.testing.assert_allclose(
            project(scene.calibration, mm, view), scene.exact_px(world, view)
        )


def test_rendered_centroids_sit_on_the_projections(scene):
    # Pixel centres at integers and the principal point at (w/2 - 0.5, h/2 - 0.5): the
    # segmented centroids of the rendered spheres agree to a small fraction of a pixel.
    tracker = StereoTracker(scene.calibration, _config())
    tracker.reset(expected_mm=_expected(scene, TISSUE_M, ROBOT_M))
    obs = tracker.update(*scene.pair(TISSUE_M, ROBOT_M))
    for view, res in (("left", obs.left), ("right", obs.right)):
        for name, world in (("tissue", TISSUE_M), ("robot", ROBOT_M)):
            err = np.linalg.norm(res.measured[name] - scene.exact_px(world, view), axis=1)
            assert err.max() < 0.15, (view, name, err)


def test_triangulating_exact_projections_returns_the_points(scene):
    world = np.concatenate([TISSUE_M, ROBOT_M])
    mm = triangulate(
        scene.calibration, scene.exact_px(world, "left"), scene.exact_px(world, "right")
    )
    np.testing.assert_allclose(mm, scene.to_left_mm(world), atol=1e-6)


def _distorted() -> StereoCalibration:
    K = np.array([[590.0, 0.0, 320.0], [0.0, 585.0, 242.0], [0.0, 0.0, 1.0]])
    rvec = np.array([0.01, -0.03, 0.005])
    import cv2

    return StereoCalibration(
        K,
        (-0.08, 0.03, 0.001, -0.0005, 0.0),
        K * [[1.01], [1.01], [1.0]],
        (-0.07, 0.02, 0.0, 0.0008, 0.0),
        cv2.Rodrigues(rvec)[0],
        (-8.0, 0.2, 0.1),
        (WIDTH, HEIGHT),
    )


@settings(max_examples=200, deadline=None, database=None)
@given(
    x=st.floats(-40, 40),
    y=st.floats(-30, 30),
    z=st.floats(60, 250),
    distorted=st.booleans(),
)
def test_triangulate_inverts_project(x, y, z, distorted):
    cal = _distorted() if distorted else StereoCalibration.from_dict(_PARALLEL.to_dict())
    X = np.array([[x, y, z]])
    back = triangulate(cal, project(cal, X, "left"), project(cal, X, "right"))
    # Undistortion is iterative; with the tight criteria it is exact to ~1e-11 mm here.
    np.testing.assert_allclose(back, X, atol=1e-6)


_K = np.array([[581.8, 0.0, 321.5], [0.0, 581.8, 240.5], [0.0, 0.0, 1.0]])
_PARALLEL = StereoCalibration(_K, None, _K, None, np.eye(3), (-8.0, 0, 0), (WIDTH, HEIGHT))


def test_triangulate_gives_nan_rows_for_points_missing_in_a_view():
    X = np.array([[0.0, 0.0, 120.0], [5.0, 2.0, 110.0], [-4.0, 1.0, 130.0]])
    left, right = project(_PARALLEL, X, "left"), project(_PARALLEL, X, "right")
    left[1] = np.nan
    right[2] = np.nan
    out = triangulate(_PARALLEL, left, right)
    np.testing.assert_allclose(out[0], X[0], atol=1e-6)
    assert np.isnan(out[1:]).all()
    assert np.isnan(project(_PARALLEL, [[0.0, 0.0, -5.0]], "left")).all()  # behind the camera


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".xml"])
def test_calibration_round_trips_through_files_and_dicts(tmp_path, suffix):
    cal = _distorted()
    assert StereoCalibration.from_dict(json.loads(json.dumps(cal.to_dict()))) == cal
    path = cal.save(tmp_path / f"stereo{suffix}")
    assert StereoCalibration.load(path) == cal


def test_opencv_sample_names_load(tmp_path):
    import cv2

    path = tmp_path / "intrinsics.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, value in (("M1", _K), ("D1", np.zeros((1, 5))), ("M2", _K), ("D2", np.zeros((1, 5)))):
        fs.write(name, value)
    fs.write("R", np.eye(3))
    fs.write("T", np.array([[-8.0], [0.0], [0.0]]))
    fs.write("image_width", WIDTH)
    fs.write("image_height", HEIGHT)
    fs.release()
    assert StereoCalibration.load(path) == _PARALLEL


def test_bad_calibrations_raise_clear_errors(tmp_path):
    R, T, size = np.eye(3), (-8.0, 0.0, 0.0), (WIDTH, HEIGHT)
    singular = _K.copy()
    singular[0, 0] = 0.0
    with pytest.raises(CalibrationError, match="K_left is not invertible"):
        StereoCalibration(singular, None, _K, None, R, T, size)
    with pytest.raises(CalibrationError, match=r"K_right must have shape \(3, 3\)"):
        StereoCalibration(_K, None, _K[:2], None, R, T, size)
    with pytest.raises(CalibrationError, match="R must be a rotation"):
        StereoCalibration(_K, None, _K, None, 2 * R, T, size)
    with pytest.raises(CalibrationError, match="T is zero"):
        StereoCalibration(_K, None, _K, None, R, (0, 0, 0), size)
    with pytest.raises(CalibrationError, match="dist_left must hold"):
        StereoCalibration(_K, (0.1, 0.2, 0.3), _K, None, R, T, size)
    with pytest.raises(CalibrationError, match="image_size"):
        StereoCalibration(_K, None, _K, None, R, T, (0, 482))
    d = _PARALLEL.to_dict()
    del d["R"]
    with pytest.raises(CalibrationError, match=r"missing \['R'\]"):
        StereoCalibration.from_dict(d)
    with pytest.raises(CalibrationError, match="no calibration file"):
        StereoCalibration.load(tmp_path / "absent.yaml")
    with pytest.raises(CalibrationError, match="use a .json"):
        _PARALLEL.save(tmp_path / "stereo.txt")


def test_triangulate_and_project_reject_bad_shapes():
    with pytest.raises(ValueError, match="same shape"):
        triangulate(_PARALLEL, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"px_left must be an \[N, 2\]"):
        triangulate(_PARALLEL, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"mm must be an \[N, 3\]"):
        project(_PARALLEL, np.zeros((3, 2)), "left")
    with pytest.raises(ValueError, match="view must be"):
        project(_PARALLEL, np.zeros((1, 3)) + 100, "middle")


# -- tracking ----------------------------------------------------------------------------
def test_tracked_markers_on_clean_renders_are_within_half_a_millimetre(scene):
    tracker = StereoTracker(scene.calibration, _config())
    tracker.reset(expected_mm=_expected(scene, *_motion(0)))
    errs = []
    for k in range(20):
        tissue, robot = _motion(k)
        obs = tracker.update(*scene.pair(tissue, robot))
        assert obs.tracking_ok and all(v.all() for v in obs.triangulated.values())
        errs.append(_errors(scene, obs, tissue, robot))
    errs = np.concatenate(errs)
    print(f"clean renders: mean {errs.mean():.3f} mm, worst {errs.max():.3f} mm")
    assert errs.mean() < CLEAN_MEAN_MM and errs.max() < CLEAN_WORST_MM


def test_tracked_markers_on_perturbed_renders_stay_within_the_measured_bound(scene):
    rng = np.random.default_rng(7)
    tracker = StereoTracker(scene.calibration, _config())
    tracker.reset(expected_mm=_expected(scene, *_motion(0)))
    errs = []
    for k in range(20):
        tissue, robot = _motion(k)
        bright = 0.7 + 0.6 * rng.random()
        pair = [
            corrupt(img, noise_std=10.0, brightness=bright, blur=5, rng=rng)
            for img in scene.pair(tissue, robot)
        ]
        obs = tracker.update(*pair)
        assert obs.tracking_ok
        errs.append(_errors(scene, obs, tissue, robot))
    errs = np.concatenate(errs)
    print(f"perturbed renders: mean {errs.mean():.3f} mm, worst {errs.max():.3f} mm")
    assert errs.mean() < NOISY_MEAN_MM and errs.max() < NOISY_WORST_MM


def test_without_a_layout_each_left_label_is_paired_with_its_own_right_image(scene):
    # Each view labels its first frame in raster order; markers on one image row may be
    # ordered differently in the two views (their rows differ by noise only), and the
    # epipolar matching must pair them anyway: every 3-D point is a true marker.
    tracker = StereoTracker(scene.calibration, _config())
    for _ in range(3):
        obs = tracker.update(*scene.pair(TISSUE_M, ROBOT_M))
        for name, world in (("tissue", TISSUE_M), ("robot", ROBOT_M)):
            exact = scene.to_left_mm(world)
            d = np.linalg.norm(obs.mm[name][:, None] - exact[None], axis=-1)
            assert d.min(axis=1).max() < 0.5 and len(set(d.argmin(axis=1))) == len(exact)
            assert obs.triangulated[name].all()
            # Stereo labels are the left view's.
            np.testing.assert_allclose(obs.px_left[name], obs.left.measured[name], atol=0.3)


def test_marker_hidden_in_one_view_is_predicted_then_recovers(scene):
    # Wrist 0 is painted over in the left image only, as an instrument shaft seen by one
    # eye of the endoscope would hide it.
    tracker = StereoTracker(scene.calibration, _config())
    tracker.reset(expected_mm=_expected(scene, *_motion(0)))
    for k in range(16):
        tissue, robot = _motion(k)
        left, right = scene.pair(tissue, robot)
        hidden = 6 <= k < 9
        if hidden:
            u, v = np.rint(scene.exact_px(robot[:1], "left")[0]).astype(int)
            left = left.copy()
            left[v - 14 : v + 15, u - 14 : u + 15] = left[5, 5]  # the plane's colour
        obs = tracker.update(left, right)
        err = _errors(scene, obs, tissue, robot)[4]
        assert obs.found_left["robot"][0] == (not hidden) and obs.found_right["robot"][0]
        assert obs.triangulated["robot"][0] == (not hidden)
        assert np.isfinite(obs.robot_mm[0]).all() and not obs.lost["robot"].any()
        # Bridged by the 3-D constant-velocity prediction (the wrist moves ~1 mm a frame).
        assert err < (1.0 if hidden else 0.5), (k, err)


def test_labels_do_not_swap_when_two_markers_pass_each_others_rows(scene):
    # Two wrists 10 mm apart sideways move in opposite directions along the image rows: at
    # the crossing both lie on one epipolar line, where matching by rows alone is ambiguous.
    tissue = TISSUE_M
    start = np.array([[-0.005, -0.012, 0.02], [0.005, 0.012, 0.02]])
    vel = np.array([[0.0, 0.0015, 0.0], [0.0, -0.0015, 0.0]])
    tracker = StereoTracker(scene.calibration, _config())
    tracker.reset(expected_mm=_expected(scene, tissue, start))
    for k in range(17):
        robot = start + k * vel
        obs = tracker.update(*scene.pair(tissue, robot))
        exact = scene.to_left_mm(robot)
        assert np.linalg.norm(obs.robot_mm - exact, axis=1).max() < 0.5, k
        assert obs.triangulated["robot"].all()


def test_marker_hidden_in_both_views_is_lost_then_found_again(scene):
    tracker = StereoTracker(scene.calibration, _config(max_misses=3))
    tracker.reset(expected_mm=_expected(scene, TISSUE_M, ROBOT_M))
    for k in range(9):
        left, right = scene.pair(TISSUE_M, ROBOT_M)
        gone = 2 <= k < 6
        if gone:
            for view, img in (("left", left), ("right", right)):
                u, v = np.rint(scene.exact_px(TISSUE_M[:1], view)[0]).astype(int)
                img[v - 12 : v + 13, u - 12 : u + 13] = img[5, 5]
        obs = tracker.update(left, right)
        assert obs.lost["tissue"][0] == (k >= 4 and gone)
        assert obs.tracking_ok == (not obs.lost["tissue"][0])
        err = np.linalg.norm(obs.tissue_mm[0] - scene.to_left_mm(TISSUE_M[:1])[0])
        assert err < 0.5  # a still marker: the prediction, then the frozen estimate, hold


def test_bad_frames_and_layouts_raise_clear_errors(scene):
    tracker = StereoTracker(scene.calibration, _config())
    good = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    with pytest.raises(ImageFormatError, match="right image is 640 x 480 pixels"):
        tracker.update(good, np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ImageFormatError, match="uint8"):
        tracker.update(good.astype(np.float32), good)
    with pytest.raises(ValueError, match=r"finite \[4, 3\] array"):
        tracker.reset(expected_mm={"tissue": np.zeros((4, 2))})
    with pytest.raises(ValueError, match="behind the left camera"):
        tracker.reset(expected_mm={"tissue": np.zeros((4, 3))})
    with pytest.raises(KeyError, match="unknown classes"):
        tracker.reset(expected_mm={"tool": np.zeros((1, 3))})
    with pytest.raises(TypeError, match="StereoCalibration"):
        StereoTracker(scene.calibration.to_dict())
    with pytest.raises(ValueError, match="depth_range_mm"):
        StereoConfig(depth_range_mm=(100.0, 50.0))
