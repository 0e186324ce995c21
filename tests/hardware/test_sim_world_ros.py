"""The fake Raven with the simulated tissue in the loop, seen through the real marker tracker."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_sim_world_follows_the_arms() -> None:
    pytest.importorskip("tissuerl.envs")
    from tissuerl.hardware.fake.sim_world import SimWorld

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
    from tissuerl.hardware.control.safety import SafetyLimits
    from tissuerl.hardware.control.servo import ServoConfig, VisualServo
    from tissuerl.hardware.fake.sim_world import SimWorld
    from tissuerl.hardware.ros.camera import MarkerTopicSource, RosImageSource
    from tissuerl.hardware.ros.link import RavenLink

    world = SimWorld()
    fake = start_fake_raven("--world", "sim", timeout_s=120.0)  # builds the MuJoCo scene
    tracker = vision.MarkerTracker()
    with RosImageSource() as camera, MarkerTopicSource() as truth:
        first = camera.read(timeout_s=20.0)
        assert first is not None
        assert first.captured_s < first.received_s  # the render's time is not the exposure's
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
                return None, frame.captured_s
            return result.positions["robot"].astype(np.float64), frame.captured_s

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
                assert result.reason is None, result
                # judge where the wrists came to rest, not the period's last (moving) frame
                time.sleep(0.2)
                at_rest, _ = measure(time.monotonic(), 2.0)
                assert at_rest is not None, misses[-3:]
                if np.all(np.linalg.norm(at_rest - desired, axis=1) < 1.0):
                    break
            assert np.all(np.linalg.norm(at_rest - desired, axis=1) < 1.0), (at_rest, result)
            seen = truth.markers(time.monotonic(), 2.0)
    np.testing.assert_allclose(seen[:2], at_rest, atol=0.5)  # the tracker sees the simulator
    np.testing.assert_allclose(seen[:2], desired, atol=1.5)  # so the wrists are there
    assert np.abs(seen[2:] - expected[2:]).max() > 0.5  # and the tissue moved
    assert fake.commands(("applied",))
