"""TrackedCamera without ROS: frames waited on by capture time, each tracked once."""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.hardware.fake.kinematic_world import FakeWorld
from tissuerl.hardware.ros.camera import Frame

vision = pytest.importorskip("tissuerl.vision")
pytest.importorskip("torchrl")

from tissuerl.hardware.env.raven_env import TrackedCamera  # noqa: E402


class ListCamera:
    """The newest of a fixed list of frames taken after ``after_s``, like RosImageSource."""

    def __init__(self, frames: list[Frame]) -> None:
        self.frames = frames

    def read(self, after_s: float, timeout_s: float) -> Frame | None:
        taken = [f for f in self.frames if f.captured_s > after_s]
        return taken[-1] if taken else None


class CountingTracker:
    def __init__(self, tracker) -> None:  # noqa: ANN001
        self.tracker, self.images = tracker, 0

    def track(self, image: np.ndarray):  # noqa: ANN201
        self.images += 1
        return self.tracker.track(image)


def test_frames_are_waited_on_by_capture_time_and_tracked_once() -> None:
    world = FakeWorld()
    moved = world.home_um + np.array([[400.0, 0, 0], [0, -400.0, 0]])
    frames = [
        Frame(world.render(pos), stamp_s=0.0, received_s=t + 0.02, seq=i + 1, captured_s=t)
        for i, (pos, t) in enumerate([(world.home_um, 1.0), (moved, 1.1)])
    ]
    tracker = CountingTracker(vision.MarkerTracker())
    start = world.markers(world.home_um)
    tracker.tracker.reset(expected={"robot": start[:2], "tissue": start[2:]})
    camera = TrackedCamera(ListCamera(frames[:1]), tracker)

    wrists, taken = camera(-np.inf, 0.1)
    np.testing.assert_allclose(wrists, world.wrist_px(world.home_um), atol=0.5)
    assert taken == 1.0  # the exposure, not the arrival
    assert camera(0.5, 0.1)[1] == 1.0 and tracker.images == 1  # the same frame: not re-tracked
    assert camera(taken, 0.1) == (None, 1.0)  # nothing taken after it yet

    camera.camera.frames = frames
    wrists, taken = camera(1.0, 0.1)
    assert taken == 1.1 and tracker.images == 2
    np.testing.assert_allclose(wrists, world.wrist_px(moved), atol=0.5)
