"""RavenLink without a ROS master: settings, inputs, event grouping, the sender loop and close.

These run in the mutation run's fast selection (docs/testing.md), which cannot run the ROS tests.
The link is never connected. Two seams stand in for rospy, and both are exercised for real by
the ROS tests beside this file (``test_robot_ros.py``, ``test_guards_ros.py``,
``test_faults_ros.py``), which run the same code against a rosmaster and the fake Raven:

- ``Recorder`` replaces the publisher (``link._pub``) or, for the sender loop, ``_publish``;
  it records what would have gone out on ``/raven_automove``.
- ``VirtualClock`` replaces the link module's ``time``: ``monotonic()`` reads virtual seconds and
  ``sleep()`` advances them, so the sender's pacing and heartbeats are checked exactly, tick by
  tick, without measuring this machine's clock.

State messages are real genpy ``raven_state`` messages (the classes load without a master).
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import RunLevel, SafetyLimits

pytest.importorskip("genpy", reason="RavenLink builds its messages with ROS's genpy")

from tissuerl.hardware.ros import link as link_module  # noqa: E402
from tissuerl.hardware.ros.graph import PublisherInfo  # noqa: E402
from tissuerl.hardware.ros.link import (  # noqa: E402
    RavenLink,
    RavenTopics,
    RavenVersionError,
    version_mismatch,
)

NO_CAMERA = SafetyLimits(require_tracking=False, state_timeout_s=1e9, tracking_timeout_s=1e9)
CURRENT_MD5 = "ce9e7f4969049d8bb365de3c98461a01"
OLD_MD5 = "173f52385e84b98995f307af4bea25a2"


def state_msg(link: RavenLink, pos_um, runlevel: int = RunLevel.PEDAL_DN, seq: int = 1):  # noqa: ANN001, ANN201
    """A genpy ``raven_state`` with the given wrist positions (microns ``[2, 3]``)."""
    import genpy

    msg = link.messages.state()
    msg.pos = [int(v) for v in np.asarray(pos_um).ravel()]
    msg.pos_d = list(msg.pos)
    msg.runlevel = int(runlevel)
    msg.hdr.seq = seq
    msg.hdr.stamp = genpy.Time(100, 0)
    return msg


class Recorder:
    """Stands in for a rospy publisher or subscriber: records messages and unregistering."""

    def __init__(self, fail: bool = False) -> None:
        self.messages: list = []
        self.unregistered = False
        self.fail = fail

    def publish(self, msg) -> None:  # noqa: ANN001
        if self.fail:
            raise OSError("connection reset")
        self.messages.append(msg)

    def unregister(self) -> None:
        self.unregistered = True


def increments(msg) -> list[list[float]]:  # noqa: ANN001
    return [[t.translation.x, t.translation.y, t.translation.z] for t in msg.tf_incr]


# ------------------------------------------------------------------------- settings and inputs
class VirtualClock:
    """Replaces the link module's ``time``: ``monotonic()`` reads ``now`` (virtual seconds),
    ``sleep()`` advances it, and after ``ticks`` sleeps stops ``link``'s sender."""

    def __init__(self, start_s: float = 1024.0) -> None:
        self.now = start_s
        self.link: RavenLink | None = None
        self.ticks = 0
        self.sleeps: list[float] = []
        self.on_sleep = lambda: None

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds
        self.on_sleep()
        if self.link is not None and len(self.sleeps) >= self.ticks:
            self.link._stop.set()


@pytest.fixture
def clock(monkeypatch) -> VirtualClock:  # noqa: ANN001
    """Virtual time for the link module (arrival times, state and tracking ages, the sender)."""
    virtual = VirtualClock()
    monkeypatch.setattr(link_module, "time", virtual)
    return virtual


def test_rate_is_checked_against_the_robots_1khz_loop() -> None:
    """A rate of zero or above the robot's 1 kHz loop is refused with the allowed range; any
    rate in (0, 1000] is accepted, slow ones included (a sender at 0.5 Hz is odd, not wrong)."""
    for rate in (0.0, -5.0, 1000.5, 2000.0):
        with pytest.raises(ValueError, match=r"rate_hz must be in \(0, 1000\], got "):
            RavenLink(rate_hz=rate)
    for rate in (0.5, 1.0, 1000.0):
        assert RavenLink(rate_hz=rate).rate_hz == rate


def test_settings_are_kept_and_defaults_filled_in() -> None:
    """What the caller passes is what the link uses (topics, message version, limits, timing);
    left out, the topics are r2_control's and the limits the safe defaults."""
    topics = RavenTopics(state="/r/state", automove="/r/move")
    limits = SafetyLimits(max_step_um=50.0)
    link = RavenLink(
        state_version="2016",
        topics=topics,
        limits=limits,
        rate_hz=200.0,
        heartbeat_s=0.25,
        connect_timeout_s=1.5,
        node_name="bench",
    )
    assert link.topics == topics and link.limits is limits
    assert link.messages.state_version == "2016" and link.messages.state._md5sum == OLD_MD5
    assert (link.rate_hz, link.heartbeat_s, link.connect_timeout_s) == (200.0, 0.25, 1.5)
    assert link.node_name == "bench"
    default = RavenLink()
    assert default.topics == RavenTopics("/ravenstate", "/raven_automove")
    assert default.limits == SafetyLimits() and default.monitor.limits is default.limits
    assert default.messages.state._md5sum == CURRENT_MD5


def test_a_fresh_link_reports_nothing_and_holds() -> None:
    """Before any state arrives the link has no state, no position, no tracking, and holds:
    it must not move a robot it has not heard from."""
    link = RavenLink()
    assert link.state is None and link.positions_um() is None
    assert link.positions_at(np.inf) is None
    assert not link.engaged_since(-np.inf)
    assert link.sent_messages == 0 and link.events == []
    inputs = link.safety_inputs()
    assert inputs.runlevel is None and inputs.state_age_s == np.inf and inputs.pos_um is None
    assert inputs.wrist_px is None and inputs.tracking_age_s == np.inf
    assert inputs.robot_moved_since_track_um is None and inputs.px_per_um is None
    assert link.hold_reason() == "no robot state received yet"


def test_states_from_the_robot_update_position_history_and_engagement(clock) -> None:  # noqa: ANN001
    """``/ravenstate`` messages (genpy, as rospy delivers them) become the link's state, its
    position history for pairing images, and its engagement record: a pedal-up state in a
    window means motion sent then may have been discarded."""
    link = RavenLink(limits=NO_CAMERA)
    link._on_state(state_msg(link, [[1, 2, 3], [4, 5, 6]], RunLevel.PEDAL_DN, seq=7))
    first = link.state
    assert first.seq == 7 and first.runlevel is RunLevel.PEDAL_DN and first.received_s == 1024.0
    np.testing.assert_array_equal(link.positions_um(), [[1, 2, 3], [4, 5, 6]])
    assert link.engaged_since(1023.0)
    assert link.hold_reason() is None
    clock.now = 1025.0
    link._on_state(state_msg(link, [[10, 20, 30], [40, 50, 60]], RunLevel.PEDAL_UP, seq=8))
    assert "PEDAL_UP" in link.hold_reason()
    clock.now = 1026.0
    link._on_state(state_msg(link, [[11, 20, 30], [40, 50, 60]], RunLevel.PEDAL_DN, seq=9))
    # a pedal-up state at or after t: not engaged throughout since t
    assert not link.engaged_since(1024.5)
    assert not link.engaged_since(1025.0)
    assert link.engaged_since(1025.5)
    # positions at a time are the last reported at or before it, the exact arrival included
    np.testing.assert_array_equal(link.positions_at(1025.0), [[10, 20, 30], [40, 50, 60]])
    np.testing.assert_array_equal(link.positions_at(1025.5), [[10, 20, 30], [40, 50, 60]])
    np.testing.assert_array_equal(link.positions_at(1024.0), [[1, 2, 3], [4, 5, 6]])
    assert link.positions_at(1023.0) is None
    clock.now = 1027.0
    link._on_state(state_msg(link, [[0, 0, 0], [0, 0, 0]], RunLevel.E_STOP, seq=10))
    assert not link.engaged_since(1026.5)


def test_position_and_sent_histories_stay_bounded_over_a_long_run() -> None:
    """A link running for hours at 1 kHz keeps a bounded window of positions and of sent
    increments: unbounded, its memory would grow by megabytes a minute until the run died."""
    link = RavenLink(limits=NO_CAMERA)
    msg = state_msg(link, np.zeros((2, 3)))
    for _ in range(1500):
        link._on_state(msg)
    assert len(link._positions) < 1500
    for i in range(3000):
        link.move(np.array([[1.0, 0, 0], [0, 0, 0]]))
        assert link._tick(float(i)) is not None
    assert len(link._history) < 3000


def test_tracking_and_jacobian_reach_the_safety_monitor(clock) -> None:  # noqa: ANN001
    """What the camera reports (wrist pixels, when measured, the image Jacobian) is what the
    safety monitor checks, together with what was sent since the picture and what the robot
    reports it moved since: were any of these lost, the image square would be checked on stale
    or missing data."""
    link = RavenLink(limits=NO_CAMERA)
    link._on_state(state_msg(link, [[100, 0, 0], [0, 200, 0]]))  # at 1024 s
    link.move(np.array([[30.0, 0, 0], [0, 0, -20.0]]))
    link._tick(1023.0)  # sent before the picture: not counted
    link.move(np.array([[5.0, 0, 0], [0, 7.0, 0]]))
    link._tick(1024.25)  # sent after it
    link.set_tracking([[200, 300], [400, 300]], 1024.0)
    link.move(np.array([[2.0, 0, 0], [0, 0, 0]]))
    link._tick(1024.5)  # counted on top of what was already sent since the picture
    link.set_image_jacobian(np.full((2, 2, 3), 0.01))
    clock.now = 1025.0
    link._on_state(state_msg(link, [[104, 0, 0], [0, 206, 0]]))  # the robot moved 4 and 6 um
    clock.now = 1025.125
    inputs = link.safety_inputs()
    np.testing.assert_array_equal(inputs.wrist_px, [[200.0, 300.0], [400.0, 300.0]])
    assert inputs.tracking_age_s == 1.125 and inputs.state_age_s == 0.125
    np.testing.assert_array_equal(inputs.moved_since_track_um, [[7, 0, 0], [0, 7, 0]])
    np.testing.assert_array_equal(inputs.px_per_um, np.full((2, 2, 3), 0.01))
    # robot-reported displacement since the picture: the report minus the position at the
    # picture, plus what was sent after that report (nothing yet)
    np.testing.assert_array_equal(inputs.robot_moved_since_track_um, [[4, 0, 0], [0, 6, 0]])
    np.testing.assert_array_equal(inputs.pos_um, [[104, 0, 0], [0, 206, 0]])
    assert inputs.runlevel == int(RunLevel.PEDAL_DN)
    link.move(np.array([[3.0, 0, 0], [0, 0, 0]]))
    link._tick(1025.0625)  # sent after the last report: not yet in it
    inputs = link.safety_inputs()
    np.testing.assert_array_equal(inputs.robot_moved_since_track_um, [[7, 0, 0], [0, 6, 0]])
    np.testing.assert_array_equal(inputs.pos_um, [[107, 0, 0], [0, 206, 0]])
    link.set_tracking(None, 1025.0)
    assert link.safety_inputs().wrist_px is None  # lost tracking reaches the monitor as lost


def test_sent_since_counts_only_what_was_sent_after_the_time() -> None:
    """A message sent exactly at ``t`` is not "sent after ``t``": an image measured in the same
    instant already shows it, and counting it twice would predict the wrist one message off."""
    link = RavenLink(limits=NO_CAMERA)
    link._on_state(state_msg(link, np.zeros((2, 3))))
    link.move(np.array([[10.0, 0, 0], [0, 0, 0]]))
    link._tick(1024.0)
    np.testing.assert_array_equal(link.sent_since_um(1024.0), np.zeros((2, 3)))
    np.testing.assert_array_equal(link.sent_since_um(1023.5), [[10, 0, 0], [0, 0, 0]])


# ------------------------------------------------------------------------------------ motion
def test_command_replaces_unsent_motion_but_keeps_the_sub_micron_remainder() -> None:
    """``command`` is "go here instead": unsent whole microns of the last command are dropped
    and only the fraction below a micron is carried, so nothing is lost to truncation and an
    old command is not added to the new one."""
    link = RavenLink(limits=NO_CAMERA)
    link.move(np.array([[250.5, 0, 0], [0, -30.25, 0]]))
    link.command(np.array([[100.0, 0, 0], [0, 10.0, 0]]))
    np.testing.assert_allclose(link.pending_um(), [[100.5, 0, 0], [0, 9.75, 0]])


def test_motion_below_a_micron_is_kept_not_rounded_up() -> None:
    """0.6 um is not sent as 1 um: the robot truncates, and a link that rounded would drift the
    arm by up to half a micron per message; the fraction waits until it adds up."""
    link = RavenLink(limits=NO_CAMERA)
    link._on_state(state_msg(link, np.zeros((2, 3))))
    link.move(np.array([[0.6, 0, 0], [0, -0.6, 0]]))
    assert link._tick(1.0) is None
    assert link.wait_idle(0.0)  # nothing whole to send
    link.move(np.array([[0.6, 0, 0], [0, -0.6, 0]]))
    np.testing.assert_array_equal(link._tick(2.0), [[1, 0, 0], [0, -1, 0]])
    np.testing.assert_allclose(link.pending_um(), [[0.2, 0, 0], [0, -0.2, 0]], atol=1e-12)


def test_a_refused_arm_loses_its_motion_and_the_other_keeps_its_own() -> None:
    """Arm 0 meets its box face; arm 1's long move, capped at the per-message limit, goes on
    over the next ticks. Dropping both would stop a healthy arm whenever the other hits a wall."""
    box = ((-1_000.0, -1_000.0, -1_000.0), (1_000.0, 1_000.0, 1_000.0))
    limits = SafetyLimits(require_tracking=False, state_timeout_s=1e9, robot_box_um=(box, box))
    link = RavenLink(limits=limits)
    link._on_state(state_msg(link, [[990, 0, 0], [0, 0, 0]]))
    link.command(np.array([[400.0, 0, 0], [0, 400.0, 0]]))
    sent = link._tick(link.state.received_s + 0.001)
    np.testing.assert_array_equal(sent, [[10, 0, 0], [0, limits.max_step_um, 0]])
    np.testing.assert_array_equal(link.pending_um(), [[0, 0, 0], [0, 400 - limits.max_step_um, 0]])


def test_a_one_arm_link_checks_its_one_arm() -> None:
    """``num_arms=1`` reaches the safety monitor: it checks one arm, not two."""
    link = RavenLink(limits=NO_CAMERA, num_arms=1)
    assert link.monitor.num_arms == 1
    link._on_state(state_msg(link, [[5, 0, 0], [0, 0, 0]]))
    link.move(np.array([[20.0, 0, 0]]))
    np.testing.assert_array_equal(link._tick(link.state.received_s), [[20, 0, 0]])


def test_wait_idle_waits_for_whole_microns_and_gives_up_at_its_timeout() -> None:
    """``wait_idle`` is True once nothing whole is left to send (a remainder is not motion) and
    False when its timeout passes first: a caller can bound the wait on a robot that stopped."""
    link = RavenLink(limits=NO_CAMERA)
    link._on_state(state_msg(link, np.zeros((2, 3))))
    link.move(np.array([[0.4, 0, 0], [0, 0, 0]]))
    assert link.wait_idle(0.0) is True
    link.move(np.array([[50.0, 0, 0], [0, 0, 0]]))
    result: list[bool] = []
    waiter = threading.Thread(target=lambda: result.append(link.wait_idle(0.05)), daemon=True)
    waiter.start()
    waiter.join(30.0)  # bounds a broken run only
    assert result == [False], "wait_idle did not return False at its timeout"
    waiter = threading.Thread(target=lambda: result.append(link.wait_idle(30.0)), daemon=True)
    waiter.start()
    link._tick(1.0)  # the sender sends it: the waiter wakes
    waiter.join(30.0)
    assert result == [False, True]


# ------------------------------------------------------------------------------ safety events
def test_refusals_group_into_runs_and_each_run_is_logged_once(caplog) -> None:  # noqa: ANN001
    """Refusals for one reason less than half a second apart are one event (start, end,
    count), logged once: a 1 kHz sender held for a minute would otherwise log 60,000 warnings.
    A new reason, or the same one after a pause of half a second, is a new event."""
    link = RavenLink()
    caplog.set_level(logging.WARNING, logger=link_module.__name__)
    for t in (1024.0, 1024.25, 1024.5):
        link._note("run level PEDAL_UP", t)
    link._note("robot state stale", 1024.75)
    link._note("run level PEDAL_UP", 1025.0)
    link._note("run level PEDAL_UP", 1025.5)  # exactly 0.5 s later: a new run
    link._note("run level PEDAL_UP", 1026.75)
    events = [(e.start_s, e.end_s, e.reason, e.count) for e in link.events]
    assert events == [
        (1024.0, 1024.5, "run level PEDAL_UP", 3),
        (1024.75, 1024.75, "robot state stale", 1),
        (1025.0, 1025.0, "run level PEDAL_UP", 1),
        (1025.5, 1025.5, "run level PEDAL_UP", 1),
        (1026.75, 1026.75, "run level PEDAL_UP", 1),
    ]
    assert [r.getMessage() for r in caplog.records] == [
        "raven: motion refused or reduced: run level PEDAL_UP",
        "raven: motion refused or reduced: robot state stale",
    ] + ["raven: motion refused or reduced: run level PEDAL_UP"] * 3
    link.events[0].count = 99  # a copy: the caller cannot rewrite the link's record
    assert link.events[0].count == 3


# ------------------------------------------------------------------------- messages and close
def test_published_messages_are_numbered_from_one_and_counted(monkeypatch) -> None:  # noqa: ANN001
    """Each message carries the next header sequence number, from 1, and ``sent_messages``
    equals the last one sent: the fault tests compare it with the robot's log to prove what
    was sent during a hold. The translations are the increments, the stamp ROS's clock."""
    import genpy
    import rospy

    stamp = genpy.Time(1234, 5678)
    monkeypatch.setattr(rospy.Time, "now", lambda: stamp)
    link = RavenLink()
    link._pub = pub = Recorder()
    link._publish(np.array([[3.0, -4.0, 5.0], [0.0, 0.0, 7.0]]))
    link._publish(np.zeros((2, 3)))
    assert [m.hdr.seq for m in pub.messages] == [1, 2] and link.sent_messages == 2
    assert pub.messages[0].hdr.stamp == stamp
    assert increments(pub.messages[0]) == [[3.0, -4.0, 5.0], [0.0, 0.0, 7.0]]
    assert increments(pub.messages[1]) == [[0.0, 0.0, 0.0]] * 2
    assert pub.messages[0]._md5sum == "409f695c901a20d6a1f90a4e55ae6f63"


def test_close_sends_a_final_hold_and_unregisters_once(monkeypatch, caplog) -> None:  # noqa: ANN001
    """Closing sends one zero-increment message, then unregisters publisher and subscriber;
    closing again (a ``finally`` after a ``with``) or closing a link never connected does
    nothing and does not raise. On a dead connection the hold is skipped with a debug line,
    and closing still succeeds: a failing robot must not make shutdown fail too."""
    import genpy
    import rospy

    monkeypatch.setattr(rospy.Time, "now", lambda: genpy.Time(1, 0))
    RavenLink().close()  # never connected
    link = RavenLink()
    link._pub, link._sub = pub, sub = Recorder(), Recorder()
    link.close()
    assert [increments(m) for m in pub.messages] == [[[0.0, 0.0, 0.0]] * 2]
    assert pub.unregistered and sub.unregistered
    link.close()
    assert len(pub.messages) == 1
    caplog.set_level(logging.DEBUG, logger=link_module.__name__)
    link._pub, link._sub = dead, sub = Recorder(fail=True), Recorder()
    link.close()
    assert dead.unregistered and sub.unregistered
    assert [r.getMessage() for r in caplog.records] == [
        "final hold message not sent: connection reset"
    ]


def test_close_stops_the_sender_thread_before_the_final_hold(monkeypatch) -> None:  # noqa: ANN001
    """``close`` stops and joins the sender before sending the hold, so the hold is the last
    message: a sender still running could send motion after it."""
    import genpy
    import rospy

    monkeypatch.setattr(rospy.Time, "now", lambda: genpy.Time(1, 0))
    link = RavenLink()
    link._pub = pub = Recorder()
    done = threading.Event()
    link._thread = threading.Thread(target=lambda: (link._stop.wait(30.0), done.set()))
    link._thread.start()
    link.close()
    assert done.is_set() and link._stop.is_set() and link._thread is None
    assert len(pub.messages) == 1


def test_close_returns_even_when_the_sender_is_stuck(monkeypatch) -> None:  # noqa: ANN001
    """A sender blocked in a publish (a robot whose socket no longer drains) does not block
    ``close`` forever: close gives up on it after a bounded wait, then sends its hold and
    unregisters, so the program can still exit."""
    import genpy
    import rospy

    monkeypatch.setattr(rospy.Time, "now", lambda: genpy.Time(1, 0))
    link = RavenLink()
    link._pub = pub = Recorder()
    release = threading.Event()
    link._thread = threading.Thread(target=release.wait, daemon=True)  # ignores the stop
    link._thread.start()
    closer = threading.Thread(target=link.close, daemon=True)
    closer.start()
    closer.join(60.0)  # bounds a broken run only
    stuck = closer.is_alive()
    release.set()
    assert not stuck, "close waited on a stuck sender without bound"
    assert pub.unregistered and len(pub.messages) == 1


# ------------------------------------------------------------------------------ version check
def test_a_wrong_raven_state_version_says_which_to_choose() -> None:
    """The error for a robot on another message version names both md5s, the node, and the
    ``state_version`` to choose, or says how to add an unknown one."""
    pub = PublisherInfo(node="/r2_control", type="raven_2/raven_state", md5sum=OLD_MD5)
    text = str(version_mismatch(pub, CURRENT_MD5, "current"))
    assert text == (
        f"robot publishes raven_2/raven_state with md5 {OLD_MD5} (node /r2_control), "
        f"tissuerl expects {CURRENT_MD5} (state_version='current'): "
        "choose state_version='2016'"
    )
    unknown = PublisherInfo(node="/r2", type="raven_2/raven_state", md5sum="0" * 32)
    assert str(version_mismatch(unknown, CURRENT_MD5, "2016")).endswith(
        "(state_version='2016'): no shipped version matches: add its .msg text to "
        "tissuerl/hardware/ros/msg"
    )


def test_the_version_check_probes_the_state_topic_within_the_connect_timeout(monkeypatch) -> None:  # noqa: ANN001
    """``connect``'s check asks the state topic's publishers for their md5 (each probe bounded
    by at most 1 s and by the connect timeout), raises on the first wrong one, and reports
    whether a right one exists, so connect keeps waiting only while there is none."""
    calls: list[tuple[str, float]] = []
    found: list[PublisherInfo] = []

    def probe(topic: str, timeout_s: float) -> list[PublisherInfo]:
        calls.append((topic, timeout_s))
        return list(found)

    monkeypatch.setattr(link_module, "probe_publishers", probe)
    link = RavenLink(topics=RavenTopics(state="/r/state"), connect_timeout_s=0.25)
    assert link._check_version() is False
    found.append(PublisherInfo("/good", "raven_2/raven_state", CURRENT_MD5))
    assert link._check_version() is True
    found += [
        PublisherInfo("/old", "raven_2/raven_state", OLD_MD5),
        PublisherInfo("/odd", "raven_2/raven_state", "0" * 32),
    ]
    with pytest.raises(RavenVersionError) as err:
        link._check_version()
    assert str(err.value) == str(version_mismatch(found[1], CURRENT_MD5, "current"))
    assert calls == [("/r/state", 0.25)] * 3
    found.clear()
    RavenLink(connect_timeout_s=3.0)._check_version()
    assert calls[-1] == ("/ravenstate", 1.0)


# ------------------------------------------------------------------------------- sender loop
class RecordingLink(RavenLink):
    """A link whose ``_publish`` records (virtual time, increment) instead of publishing."""

    def __init__(self, clock_now=lambda: 0.0, **kw) -> None:  # noqa: ANN001, ANN003
        super().__init__(**kw)
        self.clock_now = clock_now
        self.published: list[tuple[float, np.ndarray]] = []
        self.fail_next = 0

    def _publish(self, increment_um: np.ndarray) -> None:
        if self.fail_next:
            self.fail_next -= 1
            raise OSError("broken pipe")
        self.published.append((self.clock_now(), np.array(increment_um)))
        self.sent_messages += 1


def run_sender(clock: VirtualClock, ticks: int, **kw) -> RecordingLink:  # noqa: ANN003
    """A RecordingLink with an engaged state on ``clock``; ``link._send_loop()`` runs it."""
    link = RecordingLink(clock_now=clock.monotonic, limits=NO_CAMERA, **kw)
    clock.link, clock.ticks = link, ticks
    link._on_state(state_msg(link, np.zeros((2, 3))))
    return link


def test_the_sender_paces_at_its_rate_and_sends_the_motion_exactly(clock) -> None:  # noqa: ANN001
    """At 256 Hz the sender sleeps 1/256 s between ticks and sends a 5 mm move as capped
    messages, one per tick, summing to the move: a faster sender would overrun the robot's
    queue-1 subscriber, a slower one would lag the planner."""
    link = run_sender(clock, ticks=40, rate_hz=256.0)
    link.command(np.array([[5_000.0, 0, 0], [0, -90.0, 0]]))
    link._send_loop()
    assert clock.sleeps == [1.0 / 256] * 40
    moving = [(t, inc) for t, inc in link.published if np.any(inc)]
    assert [t for t, _ in moving] == [1024.0 + k / 256 for k in range(len(moving))]
    assert all(inc.shape == (2, 3) for _, inc in link.published)
    np.testing.assert_array_equal(sum(inc for _, inc in moving), [[5_000, 0, 0], [0, -90, 0]])


def test_the_default_sender_runs_at_500_hz_with_half_second_heartbeats(clock) -> None:  # noqa: ANN001
    """The defaults on the class: 500 Hz (a margin below the robot's 1 kHz loop) and, idle, a
    heartbeat at once and then after half a second (a tenth of the robot's 5 s timeout)."""
    link = run_sender(clock, ticks=260)
    link._send_loop()
    assert clock.sleeps == pytest.approx([1.0 / 500] * 260, rel=1e-9)
    (t0, _), (t1, _) = link.published
    assert 0.5 <= t1 - t0 <= 0.5 + 1.0 / 500


def test_an_idle_sender_sends_heartbeats_no_further_apart_than_heartbeat_s(clock) -> None:  # noqa: ANN001
    """Idle, the sender sends a zero message at once and then every ``heartbeat_s`` exactly
    (the longest gap allowed), so the robot never reaches its 5 s disengage timeout; it sends
    nothing in between."""
    link = run_sender(clock, ticks=16 * 4 + 1, rate_hz=256.0, heartbeat_s=1 / 16)
    link._send_loop()
    assert [t for t, _ in link.published] == [1024.0 + k / 16 for k in range(5)]
    assert all(not np.any(inc) and inc.shape == (2, 3) for _, inc in link.published)


def test_motion_goes_out_on_its_tick_and_the_next_heartbeat_follows_it(clock) -> None:  # noqa: ANN001
    """Motion commanded between heartbeats is sent on the next tick (not replaced by a due
    heartbeat), and counts as a message: the next heartbeat follows it by ``heartbeat_s``."""
    link = run_sender(clock, ticks=16 * 2 + 4, rate_hz=256.0, heartbeat_s=1 / 16)
    moved: list[float] = []

    def move_after_tick_3() -> None:
        if len(clock.sleeps) == 3:
            link.move(np.array([[7.0, 0, 0], [0, 0, 0]]))
            moved.append(clock.now)

    clock.on_sleep = move_after_tick_3
    link._send_loop()
    times = [t for t, _ in link.published]
    assert times == [1024.0, moved[0], moved[0] + 1 / 16, moved[0] + 2 / 16]
    np.testing.assert_array_equal(link.published[1][1], [[7, 0, 0], [0, 0, 0]])
    link = run_sender(clock, ticks=2, rate_hz=256.0)  # motion due with the first heartbeat
    link.move(np.array([[0, 0, 0], [0, 9.0, 0]]))
    link._send_loop()
    assert len(link.published) == 1
    np.testing.assert_array_equal(link.published[0][1], [[0, 0, 0], [0, 9, 0]])


def test_after_a_stall_the_next_message_waits_half_a_period(clock) -> None:  # noqa: ANN001
    """A tick that comes late (the machine stalled the sender for ten periods) is followed by
    the next message half a period later at the earliest, not at once: the robot's queue-1
    subscriber keeps only the newer of two messages that reach the same pass of its 1 ms loop,
    so a back-to-back pair would lose the first one's motion. The schedule then goes on at the
    rate from the late tick, without a burst of the missed ticks."""
    link = run_sender(clock, ticks=8, rate_hz=256.0)
    link.command(np.array([[5_000.0, 0, 0], [0, 0, 0]]))  # a message every tick
    period = 1 / 256

    def stall_after_tick_2() -> None:
        if len(clock.sleeps) == 2:
            clock.now += 10 * period

    clock.on_sleep = stall_after_tick_2
    link._send_loop()
    times = [t for t, _ in link.published]
    assert len(times) == 8 and all(np.any(inc) for _, inc in link.published)
    assert min(np.diff(times)) >= period / 2, np.diff(times) / period
    assert clock.sleeps == [period, period, period / 2] + [period] * 5


def test_a_failing_publish_is_logged_and_the_sender_keeps_going(clock, caplog) -> None:  # noqa: ANN001
    """A publish that raises (a dropped connection) is logged with the topic and the error, and
    the sender keeps running: a dead sender thread would silently stop the heartbeats."""
    link = run_sender(clock, ticks=3, rate_hz=256.0, heartbeat_s=1 / 256)
    link.fail_next = 1
    caplog.set_level(logging.ERROR, logger=link_module.__name__)
    link._send_loop()
    assert [r.getMessage() for r in caplog.records] == [
        "raven: publishing on /raven_automove failed: broken pipe"
    ]
    assert [t for t, _ in link.published] == [1024.0 + 1 / 256, 1024.0 + 2 / 256]


def test_the_sender_thread_sends_commanded_motion_until_stopped() -> None:
    """On a real thread: a commanded move goes out, ``wait_idle`` returns once it has, and
    setting the stop event ends the thread (what ``close`` relies on)."""
    link = RecordingLink(clock_now=time.monotonic, limits=NO_CAMERA, rate_hz=1000.0)
    link._on_state(state_msg(link, np.zeros((2, 3))))
    link.command(np.array([[1_000.0, 0, 0], [0, 0, 250.0]]))
    sender = threading.Thread(target=link._send_loop, daemon=True)
    sender.start()
    try:
        assert link.wait_idle(60.0)  # bounds a broken run only
    finally:
        link._stop.set()
        sender.join(30.0)
    assert not sender.is_alive()
    total = sum(inc for _, inc in link.published)
    np.testing.assert_array_equal(total, [[1_000, 0, 0], [0, 0, 250]])
