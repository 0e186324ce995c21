"""The servo and the safety checks in a stereo camera's frame (no ROS): wrists in mm, a
[3, 3] mm-per-micron Jacobian calibrated from x, y and z moves, 3-D workspace boxes."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import SafetyInputs, SafetyLimits, SafetyMonitor
from tissuerl.hardware.control.servo import ImageJacobian, ServoConfig, VisualServo

# The fake Raven's 3-D map: arm 0's base frame is the world's, arm 1's turned half a turn
# about z; camera frame x right, y down (world -y), z forward (world -z). mm per micron.
MM_PER_UM = np.array(
    [np.diag([1.0, -1.0, -1.0]) * 1e-3, np.diag([-1.0, 1.0, -1.0]) * 1e-3]
) + np.array([[[0.0, 1e-4, 0.0], [0.0, 0.0, 2e-4], [-1e-4, 0.0, 0.0]]] * 2)
HOME_MM = np.array([[14.0, -20.0, 108.5], [14.0, 20.0, 108.5]])


class SupportLink:
    """Applies commands instantly; the wrist cannot go farther from the camera than its
    start (the grasped tissue lies on a support), as on the fake Raven's 3-D world."""

    def __init__(self, noise_mm: float = 0.0, seed: int = 0) -> None:
        self.pos = np.zeros((2, 3))
        self.noise_mm = noise_mm
        self.rng = np.random.default_rng(seed)
        self.jacobian = None

    def wrist_mm(self) -> np.ndarray:
        mm = HOME_MM + np.einsum("aij,aj->ai", MM_PER_UM, self.pos)
        mm[:, 2] = np.minimum(mm[:, 2], HOME_MM[:, 2])  # the support
        return mm

    def positions_um(self):
        return self.pos.copy()

    def positions_at(self, t_s):
        return self.pos.copy()

    def set_tracking(self, wrist_px, measured_s):
        pass

    def set_image_jacobian(self, px_per_um):
        self.jacobian = px_per_um.copy()

    def command(self, increment_um):
        self.pos = self.pos + np.trunc(increment_um)

    def sent_since_um(self, t_s):
        return np.zeros((2, 3))

    def wait_idle(self, timeout_s):
        return True

    def start_period(self):
        pass

    def measure(self, after_s, timeout_s):
        return self.wrist_mm() + self.rng.normal(0, self.noise_mm, (2, 3)), time.monotonic()


def test_jacobian_in_mm_fits_solves_and_refines_in_three_dimensions() -> None:
    rng = np.random.default_rng(0)
    moves = rng.normal(0, 1000, (6, 3))
    jac = ImageJacobian(num_arms=2, dim=3)
    assert jac.matrix.shape == (2, 3, 3)
    jac.fit(1, moves, moves @ MM_PER_UM[1].T)
    np.testing.assert_allclose(jac.matrix[1], MM_PER_UM[1], atol=1e-15)
    want = np.array([0.5, -1.0, -2.0])  # mm, including 2 mm towards the camera
    np.testing.assert_allclose(MM_PER_UM[1] @ jac.solve(1, want, damping_px=0.0), want)
    jac.matrix[0] = MM_PER_UM[0] * 1.4
    for _ in range(200):
        d = rng.normal(0, 800, 3)
        jac.refine(0, d, MM_PER_UM[0] @ d, rate=0.5)
    np.testing.assert_allclose(jac.matrix[0], MM_PER_UM[0], atol=1e-6)
    with pytest.raises(ValueError, match="dim"):
        ImageJacobian(dim=0)


@pytest.mark.parametrize("noise_mm", [0.0, 0.1])
def test_servo_in_mm_reaches_a_lifted_3d_position(noise_mm: float) -> None:
    link = SupportLink(noise_mm)
    servo = VisualServo(link, link.measure, ServoConfig.for_camera_frame(), dim=3)
    jac = servo.calibrate()
    # one-sided moves never push into the support: the z column is the plant's, not half
    # of it (each entry from two 2 mm moves: a standard error of noise / 2 mm per micron)
    np.testing.assert_allclose(jac, MM_PER_UM, atol=1e-6 + 4.5 * noise_mm / 2000.0)
    np.testing.assert_allclose(link.pos, 0.0, atol=2)  # every calibration move undone
    desired = HOME_MM + np.array([[2.0, -3.0, -4.0], [-1.5, 2.5, -6.0]])  # lifted 4 and 6 mm
    for _ in range(3):
        result = servo.servo_to(desired, period_s=0.2)
    assert result.reason is None
    assert np.all(np.linalg.norm(link.wrist_mm() - desired, axis=1) < 0.1 + 4 * noise_mm)


def test_calibrating_both_ways_against_the_support_halves_the_z_column() -> None:
    link = SupportLink()
    servo = VisualServo(
        link, link.measure, ServoConfig.for_camera_frame(calib_signs=(1.0, -1.0)), dim=3
    )
    jac = servo.calibrate()
    # a -z move shows no depth change (the support), so the fit sees half of the z gain
    np.testing.assert_allclose(jac[:, 2, 2], 0.5 * MM_PER_UM[:, 2, 2], atol=1e-6)
    np.testing.assert_allclose(jac[:, :2], MM_PER_UM[:, :2], atol=1e-6)
    with pytest.raises(ValueError, match="calib_signs"):
        ServoConfig(calib_signs=(0.5,))


def test_safety_keeps_the_predicted_wrist_inside_a_3d_box_in_mm() -> None:
    boxes = tuple((tuple(h - [10.0, 10.0, 12.0]), tuple(h + [10.0, 10.0, 3.0])) for h in HOME_MM)
    monitor = SafetyMonitor(SafetyLimits(workspace_px=boxes, margin_px=0.5))
    wrist = HOME_MM.copy()
    wrist[0, 2] -= 11.0  # arm 0 lifted 11 mm: 0.5 mm from its box's top, with the margin
    inputs = SafetyInputs(
        runlevel=3,
        state_age_s=0.001,
        pos_um=np.zeros((2, 3)),
        wrist_px=wrist,
        tracking_age_s=0.01,
        moved_since_track_um=np.zeros((2, 3)),
        px_per_um=MM_PER_UM,
    )
    up = np.array([[0.0, 0.0, 150.0], [0.0, 0.0, 150.0]])  # robot +z: 0.15 mm towards the camera
    allowed = np.zeros((2, 3))
    for _ in range(10):  # messages sent since the frame count towards the predicted wrist
        moved = SafetyInputs(**{**inputs.__dict__, "moved_since_track_um": allowed.copy()})
        step, reason = monitor.check(up, moved)
        allowed += step
    # arm 0 stops at the box's top less the margin (0.5 mm of lift left); arm 1 is free
    assert allowed[0, 2] == pytest.approx(500.0, abs=1.0) and "workspace" in reason
    assert allowed[1, 2] == pytest.approx(1500.0)
    flat = SafetyInputs(**{**inputs.__dict__, "px_per_um": MM_PER_UM[:, :2]})
    with pytest.raises(ValueError, match="one frame"):
        monitor.check(up, flat)
    with pytest.raises(ValueError, match=r"\(2, 2\) or \(2, 3\)"):
        SafetyMonitor(SafetyLimits(workspace_px=(((0.0,) * 4, (1.0,) * 4),) * 2))
