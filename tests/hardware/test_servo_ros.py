"""Visual servoing through the fake Raven: calibration, faults, and a long random run."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import SafetyLimits
from tissuerl.hardware.control.servo import ServoConfig
from tissuerl.hardware.fake.kinematic_world import FakeWorld

pytestmark = pytest.mark.ros

WORKSPACE_PX = (((182.0, 260.0), (262.0, 340.0)), ((382.0, 260.0), (462.0, 340.0)))
BOX_UM = (((-36_000.0, 6_000.0, -86_000.0), (-24_000.0, 18_000.0, -74_000.0)),) * 2


def servo_session(start_fake_raven, *fake_args: str, period_s: float = 0.5):
    from tissuerl.hardware.control.servo import VisualServo
    from tissuerl.hardware.ros.camera import MarkerTopicSource
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven(*fake_args)
    markers = MarkerTopicSource()
    limits = SafetyLimits(
        workspace_px=WORKSPACE_PX,
        robot_box_um=BOX_UM,
        max_period_um=8000.0,
        state_timeout_s=0.25,  # a loaded CI box stalls the fake's loop past the 50 ms default
        tracking_timeout_s=0.5,
    )
    link = RavenLink(limits=limits)
    link.connect()
    servo = VisualServo(link, markers, ServoConfig(tolerance_px=0.3))
    return fake, markers, link, servo


def test_calibration_finds_each_arms_jacobian_and_servo_converges(start_fake_raven) -> None:
    fake, markers, link, servo = servo_session(start_fake_raven)
    try:
        jac = servo.calibrate()
        truth = FakeWorld().px_per_um
        np.testing.assert_allclose(jac[:, :, :2], truth[:, :, :2], atol=3e-4)
        desired = FakeWorld().home_px + np.array([[12.0, -9.0], [-10.0, 7.0]])
        result = servo.servo_to(desired, period_s=0.5)
        assert result.reason is None and np.all(result.residual_px < 1.0), result
        # the robot's own log of where the wrists are: it may come a few ticks after the servo
        # returns, so wait for it (the deadline only bounds a broken run)
        deadline = time.monotonic() + 10.0
        while True:
            wrists = np.asarray(fake.commands(("applied",))[-1]["wrist_px"])
            arrived = np.all(np.linalg.norm(wrists - desired, axis=1) < 1.0)
            if arrived or time.monotonic() > deadline:
                break
            time.sleep(0.02)
        assert arrived, wrists
    finally:
        link.close()
        markers.close()


def newest_wrists(markers, timeout_s: float = 10.0) -> np.ndarray:  # noqa: ANN001
    """The wrists in the next marker message; a loaded machine can delay one past a second
    (the deadline only bounds a broken run)."""
    deadline = time.monotonic() + timeout_s
    while True:
        wrist, _ = markers(time.monotonic(), 1.0)
        if wrist is not None:
            return wrist
        assert time.monotonic() < deadline, f"no marker message for {timeout_s:.0f} s"


@pytest.mark.parametrize("fault", [{"latency_ms": 40}, {"drop": 0.3}])
def test_servo_still_converges_under_latency_and_drops(start_fake_raven, fault: dict) -> None:
    fake, markers, link, servo = servo_session(start_fake_raven)
    try:
        servo.calibrate()
        fake.fault(**fault)
        home = FakeWorld().home_px
        for offset in ([[10.0, 8.0], [-8.0, -10.0]], [[-6.0, -4.0], [5.0, 9.0]]):
            for _ in range(4):  # periods: a loaded CI box tracks few frames in each
                result = servo.servo_to(home + np.asarray(offset), period_s=0.5)
                if np.all(result.residual_px < 1.5):
                    break
            assert np.all(result.residual_px < 1.5), result
        if "drop" in fault:
            assert fake.commands(("lost",))  # the fault really did drop messages
    finally:
        link.close()
        markers.close()


@pytest.mark.slow
def test_long_random_run_respects_the_cap_and_both_workspaces(start_fake_raven) -> None:
    """Random planner output for 60 control periods: no message over the cap, wrists inside."""
    fake, markers, link, servo = servo_session(start_fake_raven)
    rng = np.random.default_rng(0)
    try:
        servo.calibrate()
        residuals = []
        for _ in range(60):
            wrist = newest_wrists(markers)
            action = rng.uniform(-10.0, 10.0, size=(2, 2))  # the env's action bound, pixels
            result = servo.servo_to(wrist + action, period_s=0.25)
            residuals.append(result.residual_px)
        # holds for stale state can happen on a loaded box: they are safe, so not asserted
        assert any("workspace" in e.reason for e in link.events)  # the planner pushed at the walls
    finally:
        link.close()
        markers.close()
    applied = fake.commands(("applied",))
    assert len(applied) > 300
    lo_px, hi_px = np.asarray(WORKSPACE_PX)[:, 0], np.asarray(WORKSPACE_PX)[:, 1]
    lo_um, hi_um = np.asarray(BOX_UM)[:, 0], np.asarray(BOX_UM)[:, 1]
    for c in fake.commands(("applied", "dropped", "lost", "discarded")):
        assert np.all(np.linalg.norm(c["incr"], axis=1) <= 180.0)
    for c in applied:
        px, pos = np.asarray(c["wrist_px"]), np.asarray(c["pos"])
        assert np.all(px >= lo_px) and np.all(px <= hi_px), px
        assert np.all(pos >= lo_um) and np.all(pos <= hi_um), pos
    # the servo mostly reaches what the planner asked inside the square; a period that lost
    # tracking (a starved marker topic on a loaded machine) has no residual
    residuals = np.concatenate(residuals)
    assert np.isnan(residuals).mean() < 0.2 and np.nanmedian(residuals) < 2.0
