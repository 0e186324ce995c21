"""Tracking over time: labels, crossings, occlusions, lost points."""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.vision import ImageFormatError, MarkerTracker, TrackerConfig
from tissuerl.vision.synthetic import BACKGROUND_RGB, corrupt, render_scene

TISSUE = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
ROBOT = np.array([[200.0, 120.0], [440.0, 120.0]])
EXPECTED = {"tissue": TISSUE, "robot": ROBOT}


def _hide(frame: np.ndarray, p: np.ndarray, r: int = 10) -> np.ndarray:
    """Paints the background over a marker, as an occluding instrument would."""
    out = frame.copy()
    u, v = int(round(p[0])), int(round(p[1]))
    out[v - r : v + r + 1, u - r : u + r + 1] = BACKGROUND_RGB
    return out


def test_first_frame_follows_the_expected_layout_order():
    tracker = MarkerTracker()
    order = [2, 0, 3, 1]
    tracker.reset(expected={"tissue": TISSUE[order] + 4.0, "robot": ROBOT[::-1]})
    res = tracker.track(render_scene(TISSUE, ROBOT))
    np.testing.assert_allclose(res.positions["tissue"], TISSUE[order], atol=0.2)
    np.testing.assert_allclose(res.positions["robot"], ROBOT[::-1], atol=0.2)
    assert res.found["tissue"].all() and res.tracking_ok


def test_without_layout_the_first_frame_is_labelled_in_raster_order():
    tracker = MarkerTracker()
    shuffled = TISSUE[[3, 1, 2, 0]]
    res = tracker.track(render_scene(shuffled, ROBOT))
    np.testing.assert_allclose(res.positions["tissue"], TISSUE, atol=0.2)  # by v, then u


def test_crossing_markers_keep_their_labels_under_noise():
    # Two wrists pass each other 15 px apart at 6 px per frame (their discs almost touch);
    # nearest-to-last-position matching alone would flip them near the crossing.
    cfg = TrackerConfig.for_counts(num_points=1, num_arms=2)
    tracker = MarkerTracker(cfg)
    rng = np.random.default_rng(3)
    a0, b0 = np.array([200.0, 240.0]), np.array([440.0, 255.0])
    vel = np.array([6.0, 0.0])
    tracker.reset(expected={"tissue": [[320.0, 400.0]], "robot": np.stack([a0, b0])})
    for k in range(40):
        robot = np.stack([a0 + k * vel, b0 - k * vel])
        frame = corrupt(render_scene([[320.0, 400.0]], robot, lattice=False), noise_std=10, rng=rng)
        res = tracker.track(frame)
        assert np.linalg.norm(res.positions["robot"] - robot, axis=1).max() < 1.0, k


def test_marker_hidden_three_frames_is_bridged_and_recovered():
    tracker = MarkerTracker()
    tracker.reset(expected=EXPECTED)
    vel = np.array([3.0, -1.5])
    for k in range(12):
        tissue = TISSUE + k * vel
        frame = render_scene(tissue, ROBOT)
        hidden = 5 <= k < 8
        if hidden:
            frame = _hide(frame, tissue[1])
        res = tracker.track(frame)
        assert res.found["tissue"].tolist() == [True, not hidden, True, True]
        assert not res.lost["tissue"].any() and res.tracking_ok
        # Bridged by the constant-velocity prediction, recovered with its own label.
        assert np.linalg.norm(res.positions["tissue"][1] - tissue[1]) < (1.5 if hidden else 0.3)


def test_marker_hidden_longer_than_max_misses_is_lost_then_found_again():
    tracker = MarkerTracker(TrackerConfig(max_misses=5))
    tracker.reset(expected=EXPECTED)
    for k in range(12):
        frame = render_scene(TISSUE, ROBOT)
        if 2 <= k < 9:
            frame = _hide(frame, ROBOT[0])
        res = tracker.track(frame)
        misses = max(0, min(k, 9) - 1)  # consecutive misses so far
        assert res.lost["robot"][0] == (misses >= 5 and k < 9), k
        assert res.tracking_ok == (not res.lost["robot"][0])
        assert not res.lost["tissue"].any()
    np.testing.assert_allclose(res.positions["robot"], ROBOT, atol=0.2)
    assert res.found["robot"].all()


def test_speck_near_a_hidden_marker_does_not_take_its_label():
    tracker = MarkerTracker()
    tracker.reset(expected=EXPECTED)
    tracker.track(render_scene(TISSUE, ROBOT))
    frame = _hide(render_scene(TISSUE, ROBOT), TISSUE[0])
    frame[203:206, 263:266] = (0, 255, 0)  # a 9 px green speck where point 0 was
    res = tracker.track(frame)
    assert res.found["tissue"].tolist() == [False, True, True, True]
    np.testing.assert_allclose(res.positions["tissue"][0], TISSUE[0], atol=0.3)


def test_frame_without_markers_reports_all_lost_not_a_crash():
    tracker = MarkerTracker()
    empty = np.full((482, 644, 3), BACKGROUND_RGB, np.uint8)
    res = tracker.track(empty)  # no layout, nothing seen: nothing to report but "lost"
    assert all(v.all() for v in res.lost.values()) and not res.tracking_ok
    assert np.isnan(res.positions["tissue"]).all()
    tracker.reset(expected=EXPECTED)
    for _ in range(5):
        res = tracker.track(empty)
    assert all(v.all() for v in res.lost.values()) and not res.tracking_ok
    np.testing.assert_allclose(res.positions["tissue"], TISSUE)  # last belief: the layout
    res = tracker.track(render_scene(TISSUE + 2.0, ROBOT))
    assert res.tracking_ok
    np.testing.assert_allclose(res.positions["tissue"], TISSUE + 2.0, atol=0.2)


def test_measured_is_the_raw_centroid_and_nan_when_missed():
    tracker = MarkerTracker()
    tracker.reset(expected=EXPECTED)
    tracker.track(render_scene(TISSUE, ROBOT))
    res = tracker.track(_hide(render_scene(TISSUE + 1.0, ROBOT), TISSUE[2] + 1.0))
    assert np.isnan(res.measured["tissue"][2]).all()
    np.testing.assert_allclose(
        res.measured["tissue"][[0, 1, 3]], TISSUE[[0, 1, 3]] + 1.0, atol=0.15
    )


def test_reset_validates_the_layout():
    tracker = MarkerTracker()
    with pytest.raises(ValueError, match=r"\[4, 2\]"):
        tracker.reset(expected={"tissue": TISSUE[:3]})
    with pytest.raises(KeyError, match="unknown classes"):
        tracker.reset(expected={"wrists": ROBOT})
    with pytest.raises(ImageFormatError, match="uint8"):
        tracker.track(np.zeros((482, 644, 3)))
