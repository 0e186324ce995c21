"""The fake Raven with the simulated tissue in the loop, seen through the real marker tracker."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_sim_world_follows_the_arms() -> None:
    pytest.importorskip("tissuerl.envs")
    from tissuerl.hardware.sim_world import SimWorld

    world = SimWorld()
    start = world.markers()
    np.testing.assert_allclose(world.wrist_px(world.home_um), start[:2], atol=1e-6)
    pos = world.home_um + np.array([[2000.0, 0, 0], [0, 1500.0, 0]])
    for _ in range(20):
        world.advance(pos, 1 / 30)
    now = world.markers()
    np.testing.assert_allclose(now[:2], world.wrist_px(pos), atol=0.2)
    assert now[0, 0] > start[0, 0] + 5 and now[1, 1] < start[1, 1] - 5  # +x right, +y up
    assert np.abs(now[2:] - start[2:]).max() > 0.5  # the tissue moved with the grippers
    assert world.render(occluded={"tissue0"}).shape == (482, 644, 3)


def test_servo_through_sim_camera_and_marker_tracker(start_fake_raven) -> None:
    pytest.importorskip("tissuerl.envs")
    vision = pytest.importorskip("tissuerl.vision")
    from tissuerl.hardware.camera import MarkerTopicSource, RosImageSource
    from tissuerl.hardware.robot import RavenLink
    from tissuerl.hardware.safety import SafetyLimits
    from tissuerl.hardware.servo import ServoConfig, VisualServo
    from tissuerl.hardware.sim_world import SimWorld

    world = SimWorld()
    fake = start_fake_raven("--world", "sim", timeout_s=120.0)  # builds the MuJoCo scene
    tracker = vision.MarkerTracker()
    with RosImageSource() as camera, MarkerTopicSource() as truth:
        first = camera.read(timeout_s=20.0)
        assert first is not None
        expected = truth.markers(timeout_s=2.0)
        tracker.reset(expected={"robot": expected[:2], "tissue": expected[2:]})

        misses = []

        def measure(after_s: float, timeout_s: float):
            frame = camera.read(after_s, timeout_s)
            if frame is None:
                misses.append("no frame")
                return None, time.monotonic()
            result = tracker.track(frame.image)
            if not result.tracking_ok:
                misses.append(f"lost {result.lost} found {result.found}")
                return None, frame.received_s
            return result.positions["robot"].astype(np.float64), frame.received_s

        ws = world.workspace_px
        limits = SafetyLimits(
            workspace_px=tuple(map(tuple, ws.tolist())),
            state_timeout_s=0.25,
            tracking_timeout_s=0.5,
        )
        with RavenLink(limits=limits) as link:
            servo = VisualServo(link, measure, ServoConfig(tolerance_px=0.3))
            try:
                servo.calibrate()
            except RuntimeError as exc:
                raise AssertionError(f"{exc}; tracker misses: {misses[-3:]}") from exc
            desired = expected[:2] + np.array([[8.0, -6.0], [-7.0, 5.0]])
            for _ in range(8):  # periods; a loaded 2-core CI box may deliver few frames each
                result = servo.servo_to(desired, period_s=0.5)
                if np.all(result.residual_px < 1.0):
                    break
            assert result.reason is None
            assert np.all(result.residual_px < 1.0), result
            time.sleep(0.2)
            seen = truth.markers(time.monotonic(), 2.0)
    np.testing.assert_allclose(seen[:2], desired, atol=1.5)  # the simulator agrees
    assert np.abs(seen[2:] - expected[2:]).max() > 0.5  # and the tissue moved
    assert fake.commands(("applied",))
