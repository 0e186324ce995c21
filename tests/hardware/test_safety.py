"""SafetyMonitor without ROS: every hold and limit, with its reason."""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.hardware.control.safety import (
    SafetyInputs,
    SafetyLimits,
    SafetyMonitor,
    max_fraction_inside,
)
from tissuerl.hardware.ros.messages import RunLevel

BOX_UM = (((-1000.0, -1000.0, -1000.0), (1000.0, 1000.0, 1000.0)),) * 2
SQUARE_PX = (((100.0, 100.0), (200.0, 200.0)),) * 2
JAC = np.array([[[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]] * 2)  # 100 um per pixel


def inputs(**kw) -> SafetyInputs:
    base = dict(
        runlevel=int(RunLevel.PEDAL_DN),
        state_age_s=0.001,
        pos_um=np.zeros((2, 3)),
        wrist_px=np.full((2, 2), 150.0),
        tracking_age_s=0.01,
        moved_since_track_um=np.zeros((2, 3)),
        px_per_um=JAC,
    )
    base.update(kw)
    return SafetyInputs(**base)


def monitor(**kw) -> SafetyMonitor:
    kw.setdefault("robot_box_um", BOX_UM)
    kw.setdefault("workspace_px", SQUARE_PX)
    kw.setdefault("margin_px", 0.0)
    return SafetyMonitor(SafetyLimits(**kw))


STEP = np.array([[50.0, 0.0, 0.0], [0.0, -50.0, 0.0]])


def test_safe_increment_passes_unchanged() -> None:
    allowed, reason = monitor().check(STEP, inputs())
    assert reason is None
    np.testing.assert_array_equal(allowed, STEP)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (dict(runlevel=int(RunLevel.PEDAL_UP)), "run level PEDAL_UP"),
        (dict(runlevel=int(RunLevel.E_STOP)), "run level E_STOP"),
        (dict(runlevel=int(RunLevel.INIT)), "run level INIT"),
        (dict(runlevel=None, pos_um=None), "no robot state"),
        (dict(state_age_s=0.08), "robot state stale"),
        (dict(state_age_s=float("inf")), "robot state stale"),
        (dict(pos_um=np.array([[0, np.nan, 0], [0, 0, 0]])), "NaN in robot position"),
        (dict(wrist_px=None), "tracking lost"),
        (dict(wrist_px=np.array([[np.nan, 1], [2, 3]])), "tracking lost"),
        (dict(tracking_age_s=1.0), "tracking lost"),
    ],
)
def test_unsafe_conditions_hold_with_reason(change: dict, reason: str) -> None:
    allowed, why = monitor().check(STEP, inputs(**change))
    assert not allowed.any()
    assert why is not None and why.startswith(reason)


def test_nan_increment_holds() -> None:
    allowed, why = monitor().check(np.array([[np.nan, 0, 0], [1, 0, 0]]), inputs())
    assert not allowed.any() and why == "NaN in commanded increment"


def test_stale_limit_is_50_ms_by_default() -> None:
    assert monitor().check(STEP, inputs(state_age_s=0.049))[1] is None
    assert "stale" in monitor().check(STEP, inputs(state_age_s=0.051))[1]


def test_without_tracking_requirement_motion_needs_no_camera() -> None:
    m = monitor(require_tracking=False, workspace_px=None)
    allowed, why = m.check(STEP, inputs(wrist_px=None))
    assert why is None and np.array_equal(allowed, STEP)


def test_per_message_cap_scales_along_the_direction() -> None:
    big = np.array([[300.0, 400.0, 0.0], [0.0, 0.0, 0.0]])
    allowed, why = monitor().check(big, inputs())
    assert np.linalg.norm(allowed[0]) == pytest.approx(180.0)
    np.testing.assert_allclose(allowed[0] / np.linalg.norm(allowed[0]), [0.6, 0.8, 0.0])
    assert "arm 0" in why and "capped to 180" in why


def test_per_period_budget_is_refilled_by_start_period() -> None:
    m = monitor(max_period_um=120.0)
    step = np.array([[50.0, 0, 0], [0, 0, 0]])
    assert m.check(step, inputs())[1] is None
    assert m.check(step, inputs())[1] is None
    allowed, why = m.check(step, inputs())
    assert allowed[0, 0] == pytest.approx(20.0) and "per-period budget" in why
    assert not m.check(step, inputs())[0].any()
    m.start_period()
    assert m.check(step, inputs())[1] is None


def test_robot_box_stops_at_the_wall_and_lets_it_come_back() -> None:
    m = monitor(workspace_px=None)
    at = np.array([[990.0, 0, 0], [0, 0, 0]])
    allowed, why = m.check(np.array([[50.0, 0, 0], [0, 0, 0]]), inputs(pos_um=at))
    assert allowed[0, 0] == pytest.approx(10.0) and "robot box" in why
    outside = np.array([[1200.0, 0, 0], [0, 0, 0]])
    assert not m.check(np.array([[5.0, 0, 0], [0, 0, 0]]), inputs(pos_um=outside))[0].any()
    back = np.array([[-50.0, 0, 0], [0, 0, 0]])
    allowed, why = m.check(back, inputs(pos_um=outside))
    assert why is None and allowed[0, 0] == -50.0


def test_image_square_uses_the_jacobian_and_motion_since_the_frame() -> None:
    m = monitor(robot_box_um=None)
    near = np.array([[198.0, 150.0], [150.0, 150.0]])
    allowed, why = m.check(np.array([[500.0, 0, 0], [0, 0, 0]]), inputs(wrist_px=near))
    # 500 um = 5 px would cross u_max = 200 after 2 px: 200 um allowed (capped at 180 first)
    assert allowed[0, 0] == pytest.approx(180.0) and why is not None
    moved = np.array([[150.0, 0, 0], [0, 0, 0]])  # 1.5 px already sent since the frame
    allowed, why = m.check(
        np.array([[100.0, 0, 0], [0, 0, 0]]), inputs(wrist_px=near, moved_since_track_um=moved)
    )
    assert allowed[0, 0] == pytest.approx(50.0) and "image workspace" in why


def test_image_square_without_jacobian_allows_only_from_inside() -> None:
    m = monitor(robot_box_um=None)
    assert m.check(STEP, inputs(px_per_um=None))[1] is None
    outside = np.array([[250.0, 150.0], [150.0, 150.0]])
    allowed, why = m.check(STEP, inputs(px_per_um=None, wrist_px=outside))
    assert not allowed[0].any() and allowed[1, 1] == -50.0 and "no image Jacobian" in why


def test_random_increments_never_leave_either_workspace() -> None:
    rng = np.random.default_rng(0)
    m = monitor()
    pos = np.zeros((2, 3))
    px = np.full((2, 2), 150.0)
    for _ in range(3000):
        want = rng.normal(0, 150, size=(2, 3))
        allowed, _ = m.check(want, inputs(pos_um=pos, wrist_px=px))
        assert np.all(np.linalg.norm(allowed, axis=1) <= 180.0 + 1e-9)
        pos = pos + allowed
        px = px + np.einsum("aij,aj->ai", JAC, allowed)
        assert np.all(np.abs(pos) <= 1000.0 + 1e-9)
        assert np.all((px >= 100.0 - 1e-9) & (px <= 200.0 + 1e-9))
        m.start_period()


def test_limits_validate_boxes() -> None:
    with pytest.raises(ValueError, match="min < max"):
        SafetyLimits(robot_box_um=(((0, 0, 0), (0, 1, 1)),) * 2)
    with pytest.raises(ValueError, match="2 boxes"):
        SafetyMonitor(SafetyLimits(workspace_px=(((0, 0), (1, 1)),)))


def test_max_fraction_inside() -> None:
    lo, hi = np.zeros(2), np.ones(2)
    assert max_fraction_inside(np.array([0.5, 0.5]), np.array([1.0, 0.0]), lo, hi) == 0.5
    assert max_fraction_inside(np.array([0.5, 0.5]), np.array([0.1, -0.1]), lo, hi) == 1.0
    assert max_fraction_inside(np.array([2.0, 0.5]), np.array([0.1, 0.0]), lo, hi) == 0.0


def test_default_margin_keeps_predicted_wrists_three_pixels_inside() -> None:
    m = SafetyMonitor(SafetyLimits(workspace_px=SQUARE_PX))
    near = np.array([[196.5, 150.0], [150.0, 150.0]])  # u_max 200, margin 3: stop at 197
    allowed, why = m.check(np.array([[100.0, 0, 0], [0, 0, 0]]), inputs(wrist_px=near))
    assert allowed[0, 0] == pytest.approx(50.0) and "image workspace" in why


def test_image_check_also_uses_the_robots_own_report_of_motion() -> None:
    m = monitor(robot_box_um=None)
    near = np.array([[196.0, 150.0], [150.0, 150.0]])
    step = np.array([[100.0, 0, 0], [0, 0, 0]])
    # nothing sent since the frame, but the robot reports 300 um applied late (a stalled loop)
    late = np.array([[300.0, 0, 0], [0, 0, 0]])
    allowed, why = m.check(step, inputs(wrist_px=near, robot_moved_since_track_um=late))
    assert allowed[0, 0] == pytest.approx(100.0)  # 196 + 3 = 199 px: 1 px = 100 um left
    late = np.array([[350.0, 0, 0], [0, 0, 0]])
    allowed, why = m.check(step, inputs(wrist_px=near, robot_moved_since_track_um=late))
    assert allowed[0, 0] == pytest.approx(50.0) and "image workspace" in why
