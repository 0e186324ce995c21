"""RavenLink against the fake Raven node over a real rosmaster."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import SafetyLimits
from tissuerl.hardware.ros.messages import RunLevel

pytestmark = pytest.mark.ros

# A shared 2-core CI box can stall the fake's 1 kHz loop past the 50 ms default; these tests
# are about other things (the fault tests keep the default).
NO_CAMERA = SafetyLimits(require_tracking=False, state_timeout_s=0.25)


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
        time.sleep(0.1)
    cmds = fake.commands(("applied", "dropped", "lost"))
    np.testing.assert_array_equal(received_sum(fake), [[1003, -507, 2], [-339, 0, 777]])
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
    from tissuerl.hardware.ros.link import RavenConnectionError, RavenLink, RavenTopics

    t0 = time.monotonic()
    with pytest.raises(RavenConnectionError, match="is r2_control running"):
        RavenLink(topics=RavenTopics(state="/nobody/ravenstate"), connect_timeout_s=0.5).connect()
    assert time.monotonic() - t0 < 3.0


CTRL_C_SCRIPT = """
import sys, time, numpy as np
from tissuerl.hardware.ros.link import RavenLink
from tissuerl.hardware.control.safety import SafetyLimits
with RavenLink(limits=SafetyLimits(require_tracking=False, max_step_um=20.0), rate_hz=100) as link:
    link.command(np.array([[20000.0, 0, 0], [0, 0, 0]]))  # 10 s of motion at 100 x 20 um/s
    print("moving", flush=True)
    time.sleep(30)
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
    )

    def moved() -> list[dict]:
        return [c for c in fake.commands(("applied",)) if np.any(c["incr"])]

    try:
        assert proc.stdout.readline().strip() == "moving"
        deadline = time.monotonic() + 10.0  # bounds a broken run only: we wait for an event
        while not moved() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert moved(), "the robot never moved before Ctrl-C"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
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
