"""Visual servo on a linear plant (no ROS): calibration, convergence, online refinement."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from tissuerl.hardware.control.servo import ImageJacobian, ServoConfig, VisualServo
from tissuerl.hardware.fake.kinematic_world import FakeWorld


class KinematicLink:
    """Applies commands instantly to a FakeWorld; the servo's view of a RavenLink."""

    def __init__(self, world: FakeWorld, noise_px: float = 0.0, seed: int = 0) -> None:
        self.world = world
        self.pos = world.home_um.copy()
        self.noise_px = noise_px
        self.rng = np.random.default_rng(seed)
        self.jacobian = None
        self.tracked = []

    def positions_um(self):
        return self.pos.copy()

    def positions_at(self, t_s):
        return self.pos.copy()

    def set_tracking(self, wrist_px, measured_s):
        self.tracked.append(wrist_px)

    def set_image_jacobian(self, px_per_um):
        self.jacobian = px_per_um.copy()

    def command(self, increment_um):
        self.pos = self.pos + np.trunc(increment_um)

    def sent_since_um(self, t_s):
        return np.zeros((2, 3))  # commands apply instantly: nothing is in flight

    def wait_idle(self, timeout_s):
        return True

    def start_period(self):
        pass

    def measure(self, after_s, timeout_s):
        px = self.world.wrist_px(self.pos) + self.rng.normal(0, self.noise_px, (2, 2))
        return px, time.monotonic()


def test_fit_recovers_a_known_jacobian() -> None:
    rng = np.random.default_rng(1)
    true = rng.normal(0, 0.01, (2, 3))
    moves = rng.normal(0, 1000, (6, 3))
    jac = ImageJacobian(num_arms=1)
    jac.fit(0, moves, moves @ true.T)
    np.testing.assert_allclose(jac.matrix[0], true, atol=1e-12)


def test_broyden_refinement_converges_to_the_true_map() -> None:
    rng = np.random.default_rng(2)
    true = np.array([[0.008, 0.0, 0.001], [0.0, -0.008, 0.0015]])
    jac = ImageJacobian(num_arms=1)
    jac.matrix[0] = true * 1.5
    before = np.linalg.norm(jac.matrix[0] - true)
    for _ in range(300):
        d = rng.normal(0, 500, 3)
        jac.refine(0, d, true @ d, rate=0.5)
    assert np.linalg.norm(jac.matrix[0] - true) < 0.05 * before


@pytest.mark.parametrize("noise_px", [0.0, 0.3])
def test_calibrated_servo_reaches_the_desired_pixels(noise_px: float) -> None:
    world = FakeWorld()
    link = KinematicLink(world, noise_px=noise_px)
    servo = VisualServo(link, link.measure, ServoConfig(tolerance_px=0.3))
    jac = servo.calibrate()
    # Each axis is fitted from four +-step moves whose shifts are differences of two noisy
    # measurements: a standard error of noise * sqrt(2) / (2 * step) per entry. How many
    # frames the servo reads while the arm settles depends on timing, so the noise drawn does
    # too: the bound is 4.5 standard errors, plus 2e-4 for whole-micron truncation.
    step = servo.config.calib_step_um
    atol = 2e-4 + 4.5 * noise_px * np.sqrt(2) / (2 * step)
    np.testing.assert_allclose(jac[:, :, :2], world.px_per_um[:, :, :2], atol=atol)
    np.testing.assert_allclose(link.pos, world.home_um, atol=2)  # calibration moves are undone
    desired = world.home_px + np.array([[10.0, -10.0], [-8.0, 6.0]])
    result = servo.servo_to(desired, period_s=0.2)
    assert result.reason is None
    assert np.all(result.residual_px < 0.5 + 3 * noise_px)
    assert np.all(np.abs(world.wrist_px(link.pos) - desired) < 0.5 + 3 * noise_px)


def test_each_update_respects_the_cap() -> None:
    world = FakeWorld()
    link = KinematicLink(world)
    servo = VisualServo(link, link.measure, ServoConfig(max_update_um=300.0))
    servo.calibrate()
    inc = servo.increment_for(world.home_px, world.home_px + 50.0)
    assert np.all(np.linalg.norm(inc, axis=1) <= 300.0 + 1e-9)


def test_servo_stops_and_holds_when_tracking_is_lost() -> None:
    world = FakeWorld()
    link = KinematicLink(world)
    servo = VisualServo(link, link.measure)
    servo.calibrate()
    servo.measure = lambda after_s, timeout_s: (None, time.monotonic())
    start = link.pos.copy()
    result = servo.servo_to(world.home_px + 10.0, period_s=0.2)
    assert result.reason == "tracking lost" and np.isnan(result.residual_px).all()
    np.testing.assert_array_equal(link.pos, start)
    assert link.tracked[-1] is None  # the link was told, so its safety check holds


def test_servo_refuses_to_run_uncalibrated() -> None:
    link = KinematicLink(FakeWorld())
    with pytest.raises(RuntimeError, match="calibrate"):
        VisualServo(link, link.measure).servo_to(np.zeros((2, 2)), 0.1)


class SlowLink(KinematicLink):
    """A link that sends from its own thread at 2.5 mm/s, as RavenLink does at a fraction of
    the speed, and holds as RavenLink's safety check does: a tick that finds the last tracking
    older than 0.25 s drops the motion still to send. Frames come at 30 Hz."""

    def __init__(self, world: FakeWorld) -> None:
        super().__init__(world)
        self.cond = threading.Condition()
        self.pending = np.zeros((2, 3))
        self.tracked_s = time.monotonic()
        self.holds = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._send, daemon=True)
        self.thread.start()

    def _send(self) -> None:
        while not self.stop.wait(0.01):
            with self.cond:
                if not np.any(self.pending):
                    continue
                if time.monotonic() - self.tracked_s > 0.25:
                    self.pending[:] = 0.0  # refused motion is dropped, as RavenLink does
                    self.holds += 1
                else:
                    step = np.clip(self.pending, -25.0, 25.0)
                    self.pos, self.pending = self.pos + step, self.pending - step
                self.cond.notify_all()

    def set_tracking(self, wrist_px, measured_s):
        with self.cond:
            self.tracked_s = measured_s if wrist_px is not None else -np.inf

    def command(self, increment_um):
        with self.cond:
            self.pending = np.trunc(np.asarray(increment_um, dtype=np.float64))

    def wait_idle(self, timeout_s):
        with self.cond:
            return self.cond.wait_for(lambda: not np.any(self.pending), timeout_s)

    def measure(self, after_s, timeout_s):
        frame_s = 1.0 / 30.0
        time.sleep(frame_s - time.monotonic() % frame_s)  # the next frame
        with self.cond:
            return self.world.wrist_px(self.pos), time.monotonic()


def test_calibration_keeps_tracking_fresh_while_a_slow_link_sends() -> None:
    """A 1 mm calibration move takes 0.4 s to send here. Waiting for it without reading frames
    lets the tracking age past the link's 0.25 s limit: the link holds, drops the rest of the
    move and logs a safety event, and on a loaded machine (where the fake Raven's calibration
    in ``test_mbrl_raven_ros`` failed this way) five retries did not finish the move."""
    world = FakeWorld()
    link = SlowLink(world)
    try:
        jac = VisualServo(link, link.measure).calibrate()
    finally:
        link.stop.set()
        link.thread.join()
    assert link.holds == 0
    np.testing.assert_allclose(jac[:, :, :2], world.px_per_um[:, :, :2], atol=2e-4)
    np.testing.assert_allclose(link.pos, world.home_um, atol=2)


class LateCamera(KinematicLink):
    """A camera whose first answer to each new request times out (a frame later than the
    servo's ``frame_timeout_s``, as on a loaded machine); ``lost``: no frame is ever tracked."""

    def __init__(self, world: FakeWorld, lost: bool = False) -> None:
        super().__init__(world)
        self.lost, self.asked = lost, set()

    def measure(self, after_s, timeout_s):
        if self.lost or after_s not in self.asked:
            self.asked.add(after_s)
            return None, after_s
        return super().measure(after_s, timeout_s)


def test_calibration_waits_again_for_a_late_frame_and_fails_on_lost_tracking() -> None:
    """A late frame after a calibration move is waited for again, not taken for lost
    tracking (which stopped the fake Raven's runs at start-up on a loaded machine); a camera
    that never tracks the wrists still fails calibration, after ``calib_lost_s``."""
    world = FakeWorld()
    link = LateCamera(world)
    jac = VisualServo(link, link.measure).calibrate()
    np.testing.assert_allclose(jac[:, :, :2], world.px_per_um[:, :, :2], atol=2e-4)
    lost = LateCamera(world, lost=True)
    with pytest.raises(RuntimeError, match="needs wrist tracking"):
        VisualServo(lost, lost.measure, ServoConfig(calib_lost_s=0.2)).calibrate()
