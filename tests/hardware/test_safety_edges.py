"""SafetyMonitor at its edges: boundaries, exact reasons, shapes and the order of its limits.

Written against the mutants that survived the mutation run (docs/testing.md): each test says
what a user would see if that detail were wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.hardware.control.safety import (
    RunLevel,
    SafetyInputs,
    SafetyLimits,
    SafetyMonitor,
    max_fraction_inside,
)

BOX = (((-1_000.0, -1_000.0, -1_000.0), (1_000.0, 1_000.0, 1_000.0)),) * 2
SQUARE = (((100.0, 100.0), (200.0, 200.0)), ((300.0, 100.0), (400.0, 200.0)))


def inputs(**kw) -> SafetyInputs:  # noqa: ANN003
    base = dict(runlevel=RunLevel.PEDAL_DN, state_age_s=0.001, pos_um=np.zeros((2, 3)))
    base.update(kw)
    return SafetyInputs(**base)


def no_tracking(**kw) -> SafetyLimits:  # noqa: ANN003
    return SafetyLimits(require_tracking=False, **kw)


def test_limits_refuse_zero_or_negative_caps_and_accept_small_positive_ones() -> None:
    """A zero cap or budget would hold the robot forever with no hint why: refuse it up front.
    A sub-micron cap is odd but valid."""
    for kw in ({"max_step_um": 0.0}, {"max_period_um": 0.0}, {"max_step_um": -1.0}):
        with pytest.raises(ValueError, match="max_step_um and max_period_um must be positive"):
            SafetyLimits(**kw)
    SafetyLimits(max_step_um=0.5, max_period_um=0.5)


def test_max_fraction_inside_edges() -> None:
    """A coordinate outside its box but not moving does not block motion along the others (an
    arm resting on a face can slide along it), and boxes of the wrong dimension are an error,
    not a check that silently skips a coordinate."""
    lo, hi = np.zeros(2), np.ones(2)
    assert max_fraction_inside(np.array([1.5, 0.5]), np.array([0.0, 0.2]), lo, hi) == 1.0
    assert max_fraction_inside(np.array([-0.5, 0.5]), np.array([0.0, -0.2]), lo, hi) == 1.0
    with pytest.raises(ValueError):
        max_fraction_inside(np.zeros(3), np.ones(3), lo, hi)


def test_hold_reasons_name_the_cause_with_its_figures() -> None:
    """The hold reason is what an operator reads in the log: it must name the cause and the
    measured and allowed ages in milliseconds, and an unknown run level by its number."""
    monitor = SafetyMonitor(SafetyLimits(tracking_timeout_s=0.25))
    assert monitor.hold_reason(inputs(pos_um=None)) == "no robot state received yet"
    assert monitor.hold_reason(inputs(state_age_s=0.12)) == (
        "robot state stale: last /ravenstate 120 ms ago (limit 50 ms)"
    )
    assert monitor.hold_reason(inputs(runlevel=7)) == "run level 7: motion only in PEDAL_DN"
    px = np.array([[150.0, 150.0], [350.0, 150.0]])
    assert monitor.hold_reason(inputs(wrist_px=np.full((2, 2), np.nan), tracking_age_s=0.0)) == (
        "tracking lost: NaN wrist position"
    )
    assert monitor.hold_reason(inputs(wrist_px=px, tracking_age_s=0.3)) == (
        "tracking lost: last wrist position 300 ms old (limit 250 ms)"
    )


def test_ages_at_exactly_their_limit_still_move() -> None:
    """The limits are "older than": a state or a frame exactly at the limit is still valid."""
    monitor = SafetyMonitor(SafetyLimits(state_timeout_s=0.05, tracking_timeout_s=0.25))
    px = np.array([[150.0, 150.0], [350.0, 150.0]])
    assert monitor.hold_reason(inputs(state_age_s=0.05, wrist_px=px, tracking_age_s=0.25)) is None


def test_a_hold_returns_zeros_of_the_request_shape_and_integer_requests_work() -> None:
    """Callers send the allowed array as it is: a hold must be a zero per arm and axis, and an
    integer request (whole microns) must be capped like a float one, not raise."""
    monitor = SafetyMonitor(no_tracking())
    allowed, reason = monitor.check(np.ones((2, 3)), inputs(runlevel=RunLevel.PEDAL_UP))
    assert allowed.shape == (2, 3) and not allowed.any() and "PEDAL_UP" in reason
    allowed, reason = monitor.check(np.array([[300, 0, 0], [0, 0, 0]]), inputs())
    np.testing.assert_allclose(allowed, [[180, 0, 0], [0, 0, 0]])
    assert reason == "arm 0: 300 um per message capped to 180 um"


def test_the_period_budget_is_per_arm_exact_and_refilled_whole() -> None:
    """Each arm has its own budget, full again (to the micron) after start_period; a cap does not
    make the budget look more used than it is. Otherwise one busy arm would starve the other,
    or a capped move would be cut below the cap."""
    monitor = SafetyMonitor(no_tracking(max_period_um=200.0))
    monitor.check(np.array([[150.0, 0, 0], [0, 0, 0]]), inputs())
    allowed, reason = monitor.check(np.array([[0, 0, 0], [0, 100.0, 0]]), inputs())
    np.testing.assert_allclose(allowed, [[0, 0, 0], [0, 100, 0]])
    assert reason is None
    monitor.start_period()
    allowed, reason = monitor.check(np.array([[200.0, 0, 0], [0, 0, 0]]), inputs())
    np.testing.assert_allclose(allowed, [[180, 0, 0], [0, 0, 0]])  # capped, within budget
    assert reason == "arm 0: 200 um per message capped to 180 um"
    monitor.start_period()
    monitor = SafetyMonitor(no_tracking(max_step_um=500.0, max_period_um=200.0))
    monitor.start_period()
    allowed, _ = monitor.check(np.array([[200.0, 0, 0], [0, 0, 0]]), inputs())
    np.testing.assert_allclose(allowed, [[200, 0, 0], [0, 0, 0]])  # the whole budget


def test_limits_compose_a_capped_move_is_cut_again_by_the_box() -> None:
    """Cap then box: 300 um toward a face 90 um away is cut to 90 um, not to the cap's 180 um
    nor to the fraction of the uncapped move; a 1 um step through the face is refused too.
    Reasons from both arms are joined with "; "."""
    monitor = SafetyMonitor(no_tracking(robot_box_um=BOX))
    pos = np.array([[910.0, 0, 0], [0, 1_000.0, 0]])
    allowed, reason = monitor.check(np.array([[300.0, 0, 0], [0, 1.0, 0]]), inputs(pos_um=pos))
    np.testing.assert_allclose(allowed, [[90, 0, 0], [0, 0, 0]])
    assert reason == "arm 0: robot box limit; arm 1: robot box limit"


def test_the_image_square_margins_and_reasons() -> None:
    """The predicted wrist is kept margin_px inside both edges of its square; without a
    Jacobian motion is allowed only from inside (the edge itself counts as inside); each
    refusal names its cause. Without these the wrist could reach the square's edge and leave
    the camera's safe area, or be frozen on its boundary."""
    monitor = SafetyMonitor(SafetyLimits(workspace_px=SQUARE, margin_px=3.0))
    jac = np.tile(np.array([[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]), (2, 1, 1))
    px = np.array([[104.0, 150.0], [350.0, 150.0]])  # 1 px inside the lower u margin
    kw = dict(wrist_px=px, tracking_age_s=0.0, px_per_um=jac)
    allowed, reason = monitor.check(np.array([[-150.0, 0, 0], [0, 0, 0]]), inputs(**kw))
    np.testing.assert_allclose(allowed, [[-100, 0, 0], [0, 0, 0]])  # 1 px at 0.01 px/um
    assert reason == "arm 0: image workspace limit"
    edge = np.array([[103.0, 150.0], [397.0, 150.0]])  # exactly on each margin
    monitor = SafetyMonitor(SafetyLimits(workspace_px=SQUARE, margin_px=3.0))
    allowed, reason = monitor.check(
        np.array([[10.0, 0, 0], [10.0, 0, 0]]), inputs(wrist_px=edge, tracking_age_s=0.0)
    )
    np.testing.assert_allclose(allowed, [[10, 0, 0], [10, 0, 0]])
    assert reason is None
    outside = np.array([[102.0, 150.0], [350.0, 150.0]])
    allowed, reason = monitor.check(
        np.array([[10.0, 0, 0], [0, 0, 0]]), inputs(wrist_px=outside, tracking_age_s=0.0)
    )
    assert not allowed.any()
    assert reason == "arm 0: outside image workspace, no image Jacobian"


def test_a_capped_move_is_cut_again_by_the_image_square() -> None:
    """Cap then image square: the square's fraction applies to the capped move, not in place
    of the cap (which would let a long move carry the wrist past the square's margin)."""
    monitor = SafetyMonitor(SafetyLimits(workspace_px=SQUARE, margin_px=3.0))
    jac = np.tile(np.array([[0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]), (2, 1, 1))
    px = np.array([[104.0, 150.0], [350.0, 150.0]])  # 1 px (100 um) inside the margin
    kw = dict(wrist_px=px, tracking_age_s=0.0, px_per_um=jac)
    allowed, reason = monitor.check(np.array([[-300.0, 0, 0], [0, 0, 0]]), inputs(**kw))
    np.testing.assert_allclose(allowed, [[-100, 0, 0], [0, 0, 0]])
    assert reason == "arm 0: image workspace limit"
