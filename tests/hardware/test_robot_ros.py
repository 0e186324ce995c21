"""RavenLink against the fake Raven node over a real rosmaster."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

from tissuerl.hardware.control.safety import SafetyLimits
from tissuerl.hardware.ros.messages import RunLevel

pytestmark = pytest.mark.ros

# A shared 2-core CI box can stall the fake's 1 kHz loop past the 50 ms default; these tests
# are about other things (the fault tests keep the default).
NO_CAMERA = SafetyLimits(require_tracking=False, state_timeout_s=0.25)
ROOT = Path(__file__).resolve().parents[2]


def received_sum(fake) -> np.ndarray:
    """Sum of every increment that reached the node (applied, dropped by queue 1, or lost)."""
    cmds = fake.commands(("applied", "dropped", "lost"))
    return np.sum([c["incr"] for c in cmds], axis=0) if cmds else np.zeros((2, 3))


def test_connect_follows_state_in_microns(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink

    start_fake_raven("--camera-rate", "0")
    with RavenLink(limits=NO_CAMERA) as link:
        first = link.state
        assert first.runlevel is RunLevel.PEDAL_DN
        np.testing.assert_array_equal(first.pos_um, [[-30000, 12000, -80000]] * 2)
        time.sleep(0.3)
        assert link.state.seq > first.seq + 50  # a 1 kHz stream (slower on a loaded machine)
        assert link.hold_reason() is None


def test_increments_carry_remainders_and_identity_rotation(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0")
    step = np.array([[100.3, -50.7, 0.25], [-33.9, 0.0, 77.7]])
    with RavenLink(limits=NO_CAMERA) as link:
        for _ in range(10):
            link.move(step)
            time.sleep(0.01)
        assert link.wait_idle(3.0)
        np.testing.assert_allclose(link.pending_um(), [[0, 0, 0.5], [0, 0, 0]], atol=1e-9)
        total = np.array([[1003, -507, 2], [-339, 0, 777]])
        # the robot logs the last messages a few ticks after they are sent
        wait_for(lambda: np.array_equal(received_sum(fake), total), "every micron at the robot")
    cmds = fake.commands(("applied", "dropped", "lost"))
    np.testing.assert_array_equal(received_sum(fake), total)
    assert all(np.all(np.linalg.norm(c["incr"], axis=1) <= 180.0) for c in cmds)
    quats = [q for c in fake.commands() for q in c["quat"]]
    assert quats and all(q == [0.0, 0.0, 0.0, 1.0] for q in quats)


def test_large_moves_are_split_under_the_cap_and_paced(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0")
    with RavenLink(
        limits=SafetyLimits(require_tracking=False, max_step_um=100.0), rate_hz=200
    ) as link:
        t0 = time.monotonic()
        link.command(np.array([[3000.0, 0, 0], [0, -1500.0, 0]]))
        assert link.wait_idle(3.0)
        took = time.monotonic() - t0
        time.sleep(0.2)  # let the node log the last messages
    moving = [c for c in fake.commands(("applied", "dropped", "lost")) if np.any(c["incr"])]
    assert len(moving) >= 30 and took >= 29 / 200  # 30 messages of <= 100 um at <= 200 Hz
    assert max(np.linalg.norm(c["incr"], axis=1).max() for c in moving) <= 100.0
    np.testing.assert_array_equal(received_sum(fake), [[3000, 0, 0], [0, -1500, 0]])


def test_heartbeats_keep_the_robot_engaged(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0", "--heartbeat-timeout", "0.8")
    with RavenLink(limits=NO_CAMERA, heartbeat_s=0.3) as link:
        time.sleep(2.0)
        assert link.state.runlevel is RunLevel.PEDAL_DN
    assert not [r for r in fake.records() if r.get("event") == "heartbeat timeout"]
    beats = [c for c in fake.commands() if not np.any(c["incr"])]
    assert len(beats) >= 5


def test_without_heartbeats_the_fake_disengages_and_the_link_holds(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0", "--heartbeat-timeout", "0.5")
    with RavenLink(limits=NO_CAMERA, heartbeat_s=60.0) as link:
        time.sleep(1.0)
        assert link.state.runlevel is RunLevel.PEDAL_UP
        assert "PEDAL_UP" in link.hold_reason()
        link.command(np.array([[500.0, 0, 0], [0, 0, 0]]))
        time.sleep(0.2)
        assert any("PEDAL_UP" in e.reason for e in link.events)
    assert [r for r in fake.records() if r.get("event") == "heartbeat timeout"]
    assert not [c for c in fake.commands(("applied", "discarded")) if np.any(c["incr"])]


def test_wrong_message_version_is_reported_not_hung(start_fake_raven) -> None:
    from tissuerl.hardware.ros.link import RavenLink, RavenVersionError

    start_fake_raven("--camera-rate", "0", "--state-version", "2016")
    t0 = time.monotonic()
    with pytest.raises(RavenVersionError) as err:
        RavenLink(state_version="current", limits=NO_CAMERA).connect()
    assert time.monotonic() - t0 < 5.0
    text = str(err.value)
    assert "173f52385e84b98995f307af4bea25a2" in text
    assert "ce9e7f4969049d8bb365de3c98461a01" in text
    assert "state_version='2016'" in text
    with RavenLink(state_version="2016", limits=NO_CAMERA) as link:
        assert link.state.runlevel is RunLevel.PEDAL_DN


def test_no_robot_is_a_bounded_connection_error(ros_node) -> None:
    """No state publisher: connect keeps looking for its whole timeout (a robot still starting
    gets that long), then says what is missing and where it looked."""
    from tissuerl.hardware.ros.link import RavenConnectionError, RavenLink, RavenTopics

    t0 = time.monotonic()
    with pytest.raises(RavenConnectionError) as err:
        RavenLink(topics=RavenTopics(state="/nobody/ravenstate"), connect_timeout_s=0.5).connect()
    took = time.monotonic() - t0
    assert 0.5 <= took < 3.0  # the code's own deadline: at least its timeout, and bounded
    assert str(err.value) == (
        f"no node publishes /nobody/ravenstate on the ROS master at {ros_node} after 0.5 s: "
        "is r2_control running?"
    )


def test_an_unreachable_master_is_a_connection_error(ros_node, monkeypatch) -> None:  # noqa: ANN001
    """A wrong ``ROS_MASTER_URI`` is reported as such, with the URI, not as a socket error."""
    import socket

    from tissuerl.hardware.ros.link import RavenConnectionError, RavenLink

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        uri = f"http://127.0.0.1:{s.getsockname()[1]}"
    monkeypatch.setenv("ROS_MASTER_URI", uri)
    with pytest.raises(RavenConnectionError, match=rf"^ROS master at {uri} unreachable: .+"):
        RavenLink(connect_timeout_s=0.5).connect()


def test_a_robot_that_sends_no_state_is_a_bounded_connection_error(start_fake_raven) -> None:
    """A state publisher that sends nothing (a robot node hung after start) makes connect fail
    after its timeout with the topic named, instead of waiting forever or starting a sender
    with no state to check motion against."""
    from tissuerl.hardware.ros.link import RavenConnectionError, RavenLink

    fake = start_fake_raven("--camera-rate", "0")
    fake.fault(stale_s=60.0)
    link = RavenLink(limits=NO_CAMERA, connect_timeout_s=0.5)
    with pytest.raises(RavenConnectionError) as err:
        link.connect()
    assert str(err.value) == "no message on /ravenstate within 0.5 s"
    assert not [t for t in threading.enumerate() if t.name == "raven-sender"]


def test_nobody_listening_for_motion_is_a_bounded_connection_error(start_fake_raven) -> None:
    """State arrives but nothing subscribes to the motion topic (a misnamed topic): connect
    waits a further timeout for a subscriber, then names the topic and who listens to it."""
    from tissuerl.hardware.ros.link import RavenConnectionError, RavenLink, RavenTopics

    start_fake_raven("--camera-rate", "0")
    topics = RavenTopics(automove="/nobody/raven_automove")
    t0 = time.monotonic()
    with pytest.raises(RavenConnectionError) as err:
        RavenLink(topics=topics, limits=NO_CAMERA, connect_timeout_s=0.5).connect()
    assert time.monotonic() - t0 >= 0.5
    assert str(err.value) == "nobody subscribes to /nobody/raven_automove (master lists [])"


def test_the_link_takes_the_newest_state_and_close_leaves_nothing_behind(start_fake_raven) -> None:
    """The state subscription keeps only the newest message and disables Nagle's algorithm (a
    backlog or batching of 1 kHz states would make every check use an old position). The
    sender runs on one daemon thread, ``raven-sender``; close stops it, unsubscribes (no state
    reaches a closed link) and unpublishes, and closing again does nothing."""
    import rospy

    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0")
    link = RavenLink(limits=NO_CAMERA)
    link.connect()
    try:
        assert link._sub.impl.queue_size == 1 and link._sub.impl.tcp_nodelay
        senders = [t for t in threading.enumerate() if t.name == "raven-sender"]
        assert len(senders) == 1 and senders[0].daemon and senders[0].is_alive()
        wait_for(lambda: fake.commands(), "a first heartbeat at the robot")
    finally:
        link.close()
    assert not senders[0].is_alive()
    sent = link.sent_messages
    seen: list[int] = []
    probe = rospy.Subscriber("/ravenstate", link.messages.state, lambda m: seen.append(1))
    try:
        wait_for(lambda: len(seen) >= 50, "50 states after close")
        seq = link.state.seq
        wait_for(lambda: len(seen) >= 100, "50 more states")
        assert link.state.seq == seq  # unsubscribed: the closed link no longer follows
    finally:
        probe.unregister()
    link.close()
    assert link.sent_messages == sent
    wait_for(lambda: len(fake.commands()) >= sent, "the robot to log every message")
    last = max(fake.commands(), key=lambda c: c["seq"])
    assert last["seq"] == sent and not np.any(last["incr"])  # the close's hold came last


FORGOT_CLOSE_SCRIPT = """
import sys
import rospy
from tissuerl.hardware.control.safety import SafetyLimits
from tissuerl.hardware.ros.link import RavenLink, ensure_node
if sys.argv[1:] == ["node-first"]:
    ensure_node()  # as the camera sources and the dry run do, before any link
link = RavenLink(limits=SafetyLimits(require_tracking=False, state_timeout_s=0.25))
link.connect()
print(rospy.get_name(), flush=True)
"""


def test_a_script_that_never_closes_still_exits_and_nodes_do_not_clash(start_fake_raven) -> None:
    """Two scripts that connect and end without ``close`` (an exception before the ``with``,
    a notebook cell): each exits rather than hang on a sender thread that never stops, and
    both run at once, each its own anonymous ``/tissuerl_...`` node (made by the link, or
    before it by ``ensure_node()``); ROS would shut down the first of two nodes with one name
    (a dry run beside a running experiment)."""
    start_fake_raven("--camera-rate", "0")
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", FORGOT_CLOSE_SCRIPT, *args],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for args in ([], ["node-first"])
    ]
    names = []
    try:
        for proc in procs:
            out, err = proc.communicate(timeout=60)  # bounds a hung exit only
            assert proc.returncode == 0, err
            names.append(out.strip())
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert all(n.startswith("/tissuerl_") for n in names) and names[0] != names[1], names


CTRL_C_SCRIPT = """
import sys, time, numpy as np
from tissuerl.hardware.ros.link import RavenLink
from tissuerl.hardware.control.safety import SafetyLimits
# state_timeout_s as NO_CAMERA's: a stall past 50 ms would hold the link and drop the whole move
limits = SafetyLimits(require_tracking=False, max_step_um=20.0, state_timeout_s=0.25)
with RavenLink(limits=limits, rate_hz=100) as link:
    print("moving", flush=True)
    while True:  # re-commanded: a hold (a stall on a loaded machine) drops motion for good
        link.command(np.array([[20000.0, 0, 0], [0, 0, 0]]))  # 10 s at 100 x 20 um/s
        time.sleep(0.1)
"""


def test_ctrl_c_stops_motion_and_exits_cleanly(start_fake_raven) -> None:
    import os
    import signal
    import subprocess
    import sys

    fake = start_fake_raven("--camera-rate", "0")
    proc = subprocess.Popen(
        [sys.executable, "-c", CTRL_C_SCRIPT],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # A test run started in the background (``cmd &`` without job control, nohup in CI)
        # ignores SIGINT, and the script would inherit that: Python then installs no
        # KeyboardInterrupt handler and the Ctrl-C below would be lost.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )

    def moved() -> list[dict]:
        return [c for c in fake.commands(("applied",)) if np.any(c["incr"])]

    try:
        assert proc.stdout.readline().strip() == "moving"
        deadline = time.monotonic() + 30.0  # bounds a broken run only: we wait for an event
        while not moved() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert moved(), "the robot never moved before Ctrl-C"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)  # bounds a broken run only: a loaded machine exits rospy slowly
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    # The close's hold is the link's last message, published synchronously before the process
    # exited: wait until the node has logged it, then judge by sequence, not by time.
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        cmds = fake.commands(("applied", "dropped", "lost"))
        if cmds and not np.any(cmds[-1]["incr"]):
            break
        time.sleep(0.02)
    last = max(cmds, key=lambda c: c["seq"])
    assert not np.any(last["incr"]), last  # the last message the robot got is a hold
    assert all(c["seq"] < last["seq"] for c in cmds if np.any(c["incr"]))  # nothing after it
    total_x = sum(c["incr"][0][0] for c in fake.commands(("applied",)))
    assert 0 < total_x < 20_000  # the 10 s move was cut short, not finished
    assert proc.returncode != 0  # KeyboardInterrupt reached the user, after the clean close


def test_dry_run_checks_everything_and_sends_nothing(start_fake_raven) -> None:
    from tissuerl.hardware.ros.camera import MarkerTopicSource
    from tissuerl.hardware.ros.dry_run import dry_run

    fake = start_fake_raven()
    with MarkerTopicSource() as markers:
        report = dry_run(measure=markers)
    assert report.ok, report.summary()
    assert report.state.runlevel is RunLevel.PEDAL_DN and report.wrist_px.shape == (2, 2)
    assert "OK: ready to run" in report.summary()
    fake.fault(pedal="up")
    time.sleep(0.05)
    report = dry_run(state_version="2016")
    assert not report.ok
    assert any("state_version='current'" in p for p in report.problems), report.problems
    assert not fake.commands(("applied", "discarded", "dropped", "lost"))  # nothing was sent
