"""Guards of the safety monitor and the link's sender, tick by tick (no ROS master, no threads).

``RavenLink._tick`` is the sender thread's decision for one message; driving it by hand with a
state set on the link checks the bookkeeping exactly, without the timing of a running robot.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import RunLevel, SafetyInputs, SafetyLimits, SafetyMonitor

BOX_UM = (((-1_000.0, -1_000.0, -1_000.0), (1_000.0, 1_000.0, 1_000.0)),) * 2


def test_a_nan_state_age_holds_like_a_stale_state() -> None:
    """A NaN age (a clock read that failed, a state without a receive time) compares False
    with every limit: without the ``isfinite`` guard the monitor would treat a robot state of
    unknown age as fresh and let motion through on it."""
    monitor = SafetyMonitor(SafetyLimits(require_tracking=False))
    inputs = SafetyInputs(runlevel=RunLevel.PEDAL_DN, state_age_s=np.nan, pos_um=np.zeros((2, 3)))
    allowed, reason = monitor.check(np.array([[100.0, 0, 0], [0, 0, 0]]), inputs)
    assert not np.any(allowed)
    assert reason is not None and reason.startswith("robot state stale"), reason
    fresh = SafetyInputs(runlevel=RunLevel.PEDAL_DN, state_age_s=0.001, pos_um=np.zeros((2, 3)))
    assert monitor.hold_reason(fresh) is None  # the same inputs with a known age move


@pytest.fixture
def link():
    """A RavenLink that is never connected: its state is set by hand, its ticks called by hand."""
    pytest.importorskip("genpy", reason="RavenLink builds its messages with ROS's genpy")
    from tissuerl.hardware.ros.link import RavenLink

    return RavenLink(limits=SafetyLimits(require_tracking=False, robot_box_um=BOX_UM))


def set_state(link, pos_um, runlevel: RunLevel = RunLevel.PEDAL_DN) -> float:  # noqa: ANN001
    from tissuerl.hardware.ros.messages import RavenState

    now = time.monotonic()
    pos = np.asarray(pos_um, dtype=np.float64)
    link._state = RavenState(pos, pos, runlevel, 0, 0.0, now, 1)
    return now


def test_motion_refused_during_a_hold_is_dropped_not_replayed(link) -> None:
    """A move commanded while the pedal is up is thrown away: when the operator presses the
    pedal again the robot stays where it is. Were it kept, the arm would jump by a move that
    was decided on an old picture of the scene the moment the hold clears."""
    now = set_state(link, np.zeros((2, 3)), RunLevel.PEDAL_UP)
    link.command(np.array([[500.0, 0, 0], [0, -300.0, 0]]))
    sent = link._tick(now)
    np.testing.assert_array_equal(sent, np.zeros((2, 3)))
    np.testing.assert_array_equal(link.pending_um(), np.zeros((2, 3)))
    assert "PEDAL_UP" in link.events[-1].reason
    now = set_state(link, np.zeros((2, 3)), RunLevel.PEDAL_DN)
    assert link._tick(now) is None  # nothing left to send once the hold clears
    assert link.sent_since_um(-np.inf).tolist() == np.zeros((2, 3)).tolist()


def test_the_robot_box_stops_the_arm_at_its_face_and_drops_the_rest(link) -> None:
    """An arm 50 um inside its box's +x face, commanded 400 um outward, moves the 50 um to the
    face and no further, later ticks included; the other arm's move is untouched. Without the
    box a long planner move would carry the arm out of the space it was cleared to work in."""
    now = set_state(link, [[950.0, 0, 0], [0, 0, 0]])
    link.command(np.array([[400.0, 0, 0], [0, 120.0, 0]]))
    sent = link._tick(now)
    np.testing.assert_array_equal(sent, [[50, 0, 0], [0, 120, 0]])
    assert link.events[-1].reason == "arm 0: robot box limit"
    now = set_state(link, [[1000.0, 0, 0], [0, 120.0, 0]])
    assert link._tick(now) is None  # the refused 350 um were dropped, not kept for later
    now = set_state(link, [[1000.0, 0, 0], [0, 120.0, 0]])
    link.command(np.array([[-100.0, 0, 0], [0, 0, 0]]))
    np.testing.assert_array_equal(link._tick(now), [[-100, 0, 0], [0, 0, 0]])  # back inward


def test_ticks_send_at_the_cap_and_keep_the_remainder(link) -> None:
    """A move larger than one message goes out at the per-message cap, whole microns at a time,
    until it is all sent: the robot receives exactly what was commanded, never a bigger jump."""
    link = type(link)(limits=SafetyLimits(require_tracking=False, max_step_um=100.0))
    total = np.zeros((2, 3))
    link.command(np.array([[250.5, 0, 0], [0, 0, -30.0]]))
    for _ in range(10):
        now = set_state(link, total)
        sent = link._tick(now)
        if sent is None:
            break
        assert np.all(np.linalg.norm(sent, axis=1) <= 100.0)
        total += sent
    np.testing.assert_array_equal(total, [[250, 0, 0], [0, 0, -30]])
    np.testing.assert_allclose(link.pending_um(), [[0.5, 0, 0], [0, 0, 0]])
    assert link.events == []  # nothing was refused: the cap is the link's pacing, not a limit


def test_the_robot_box_counts_what_was_sent_after_the_last_report(link) -> None:
    """Ticks come at 500 Hz, reports at 1 kHz, but a loaded machine delivers a report late: the
    box is checked where the arm will be once what was already sent arrives. Checked on the
    report alone, every message sent before the next report would be allowed to the same face
    (the arm passing it by a message per tick: found by the random-push test under load)."""
    now = set_state(link, [[900.0, 0, 0], [0, 0, 0]])
    link.move(np.array([[60.0, 0, 0], [0, 0, 0]]))
    np.testing.assert_array_equal(link._tick(now + 0.001), [[60, 0, 0], [0, 0, 0]])
    link.move(np.array([[60.0, 0, 0], [0, 0, 0]]))  # no new report: the arm is at 960 um
    np.testing.assert_array_equal(link._tick(now + 0.003), [[40, 0, 0], [0, 0, 0]])
    link.move(np.array([[60.0, 0, 0], [0, 0, 0]]))
    np.testing.assert_array_equal(link._tick(now + 0.005), np.zeros((2, 3)))
    assert link.events[-1].reason == "arm 0: robot box limit"
