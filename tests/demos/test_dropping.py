"""Transitions where two markers of a class come close enough to swap labels are dropped."""

from __future__ import annotations

import numpy as np

from tissuerl.demos import DemoRecorder, load_demonstrations
from tissuerl.vision import TrackerConfig
from tissuerl.vision.synthetic import render_scene


def _record(path, tissue_frames, robot):
    with DemoRecorder(
        path,
        fps=2.0,
        control_period=0.5,
        classes=TrackerConfig().classes,
        layout={"tissue": tissue_frames[0], "robot": robot},
        source="synthetic",
    ) as rec:
        for tissue in tissue_frames:
            rec.write(render_scene(tissue, robot))
    return path


def _crossing(offset_v: float) -> list[np.ndarray]:
    frames = []
    for i in range(11):
        frames.append(
            np.array(
                [
                    [250.0 + 10 * i, 200.0],
                    [350.0 - 10 * i, 200.0 + offset_v],
                    [300.0, 330.0],
                    [420.0, 380.0],
                ]
            )
        )
    return frames


ROBOT = np.array([[200.0, 420.0], [450.0, 250.0]])


def test_markers_passing_close_drop_the_transitions_around_it(tmp_path):
    frames = _crossing(offset_v=16.0)  # frame 5: the two points 16 px apart, not touching
    summary = load_demonstrations(
        _record(tmp_path / "cross.mkv", frames, ROBOT), progress=False, verbose=False
    )
    assert summary.dropped == {"swap": 2}  # transitions 4 (frames 4-5) and 5 (frames 5-6)
    assert summary.kept == 8
    td = summary.transitions
    expect = np.stack([frames[j] for j in range(10) if j not in (4, 5)])
    np.testing.assert_allclose(td["tissue_px"].numpy(), expect, atol=0.3)
    np.testing.assert_allclose(td["action"].numpy(), 0.0, atol=0.3)


def test_markers_far_apart_keep_every_transition(tmp_path):
    frames = _crossing(offset_v=60.0)
    summary = load_demonstrations(
        _record(tmp_path / "apart.mkv", frames, ROBOT), progress=False, verbose=False
    )
    assert summary.num_dropped == 0 and summary.kept == 10
    velocity = summary.transitions["next", "tissue_px"] - summary.transitions["tissue_px"]
    np.testing.assert_allclose(velocity[:, 0].numpy(), [[10.0, 0.0]] * 10, atol=0.3)
    np.testing.assert_allclose(velocity[:, 1].numpy(), [[-10.0, 0.0]] * 10, atol=0.3)


def test_a_marker_hidden_for_many_frames_is_lost_then_found_again(tmp_path):
    tissue = _crossing(offset_v=60.0)[0]
    path = tmp_path / "hidden.mkv"
    with DemoRecorder(
        path,
        fps=2.0,
        control_period=0.5,
        classes=TrackerConfig().classes,
        layout={"tissue": tissue, "robot": ROBOT},
    ) as rec:
        for i in range(11):
            shown = tissue if not 3 <= i <= 8 else np.delete(tissue, 2, axis=0)
            rec.write(render_scene(shown, ROBOT))
    summary = load_demonstrations(path, progress=False, verbose=False)
    # Missed from frame 3, lost from its fifth miss (frame 7, TrackerConfig.max_misses), seen
    # again at frame 9: transitions 2-5 touch misses, 6-8 touch the lost track.
    assert summary.dropped == {"occluded": 4, "lost": 3}
    assert summary.kept == 3
    np.testing.assert_allclose(summary.transitions["tissue_px"][-1].numpy(), tissue, atol=0.3)
