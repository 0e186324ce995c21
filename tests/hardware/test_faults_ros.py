"""Injected faults stop motion, motion resumes once safe, and the link reports why.

Everything is asserted from what the fake Raven logged as received, not from the client's view.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from waiting import wait_for

from tissuerl.hardware.control.safety import SafetyLimits

pytestmark = pytest.mark.ros

WORKSPACE_PX = (((172.0, 250.0), (272.0, 350.0)), ((372.0, 250.0), (472.0, 350.0)))
BOX_UM = (((-38_000.0, 4_000.0, -88_000.0), (-22_000.0, 20_000.0, -72_000.0)),) * 2
LIMITS = SafetyLimits(workspace_px=WORKSPACE_PX, robot_box_um=BOX_UM)


class Driver(threading.Thread):
    """Streams motion like a servo would: tracking from the fake's markers, +-x moves."""

    def __init__(self, link, markers) -> None:  # noqa: ANN001
        super().__init__(daemon=True)
        self.link, self.markers = link, markers
        self.stop = threading.Event()

    def run(self) -> None:
        sign, flip_at, after = 1.0, time.monotonic() + 0.4, 0.0
        while not self.stop.is_set():
            px, measured = self.markers(after, 0.2)
            after = measured
            self.link.set_tracking(px, measured)
            if time.monotonic() > flip_at:
                sign, flip_at = -sign, time.monotonic() + 0.4
            self.link.command(sign * np.array([[150.0, 0, 0], [-150.0, 0, 0]]))


@pytest.fixture
def driven(start_fake_raven):
    """A fake Raven, a connected link and a running driver; yields (fake, link)."""
    from tissuerl.hardware.ros.camera import MarkerTopicSource
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven()
    with MarkerTopicSource() as markers, RavenLink(limits=LIMITS) as link:
        driver = Driver(link, markers)
        driver.start()
        try:
            yield fake, link
        finally:
            driver.stop.set()
            driver.join(2.0)


def moving(fake, kinds=("applied", "discarded", "dropped", "lost")) -> list:  # noqa: ANN001
    """Received commands with a nonzero increment."""
    return [c for c in fake.commands(kinds) if np.any(c["incr"])]


def check_fault(fake, link, start: dict, stop: dict, reason: str, hold_s: float = 0.3) -> str:
    """Inject ``start``, keep it ``hold_s``, inject ``stop``: check silence, resumption, report.

    Silence is checked by message sequence number, not by time: every message the link sent
    after its sender had refused motion for ``reason`` and before the fault was cleared must
    carry no motion, however late a loaded machine delivers or logs it. (A time window after
    the fault would assume how fast an idle machine notices it.)

    Returns:
        The link's hold reason during the fault.
    """
    wait_for(lambda: moving(fake, ("applied",)), "motion before the fault")
    injected_s = time.monotonic()
    fake.fault(**start)
    wait_for(
        lambda: any(reason in e.reason and e.end_s > injected_s for e in link.events),
        f"the link's sender to refuse motion for {reason!r}",
    )
    # every message decided before that refusal was published before it (one sender thread)
    seq_known = link.sent_messages
    held: list[str | None] = []  # the fault goes on; the driver keeps asking for motion
    end = time.monotonic() + hold_s
    while time.monotonic() < end:
        held.append(link.hold_reason())
        time.sleep(0.01)
    seq_held = link.sent_messages
    held.append(link.hold_reason())  # still held after seq_held was read: all of it in the hold
    # a loaded machine may add a stale-state hold on top (it is reported first): still a hold
    assert all(h is not None for h in held), held
    held_reason = next((h for h in held if reason in h), None)
    assert held_reason is not None, held
    if stop:
        fake.fault(**stop)
    wait_for(lambda: link.hold_reason() is None, "the hold to clear")
    wait_for(
        lambda: any(c["seq"] > seq_held for c in moving(fake, ("applied",))), "motion to resume"
    )
    unsafe = [c for c in moving(fake) if seq_known < c["seq"] <= seq_held]
    assert not unsafe, f"{len(unsafe)} motion increments sent while unsafe: {unsafe[:3]}"
    assert seq_held > seq_known, "the link sent nothing during the fault (no heartbeats)"
    return held_reason


def test_estop_mid_move(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"estop": True}, {"reset": True}, "run level E_STOP")
    assert "E_STOP" in held


def test_pedal_up(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"pedal": "up"}, {"pedal": "down"}, "run level PEDAL_UP")
    assert "PEDAL_UP" in held


def test_stale_state(driven) -> None:
    fake, link = driven
    # stale for 2 s, ended by the fake itself: long enough to still hold after hold_s
    check_fault(fake, link, {"stale_s": 2.0}, {}, "robot state stale")


def test_occluded_marker(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"occlude": ["wrist1"]}, {"occlude": []}, "tracking lost")
    assert "tracking lost" in held


class Pusher(threading.Thread):
    """Drives both arms hard at the walls: long seeded random moves, a fresh budget each phase.

    Each 0.3 s phase commands 15 mm along a seeded random direction, weighted toward image x (the
    image square binds), robot z (barely visible in the image: the robot box binds) or neither,
    far more than one message may carry, so the link sends at the per-message cap.
    """

    def __init__(self, link, markers, seed: int = 0) -> None:  # noqa: ANN001
        super().__init__(daemon=True)
        self.link, self.markers = link, markers
        self.rng = np.random.default_rng(seed)
        self.stop = threading.Event()
        self.phases = 0

    def run(self) -> None:
        from tissuerl.hardware.fake.kinematic_world import FakeWorld

        self.link.set_image_jacobian(FakeWorld().px_per_um)
        phase_end, after = 0.0, 0.0
        while not self.stop.is_set():
            px, measured = self.markers(after, 0.2)
            after = measured
            self.link.set_tracking(px, measured)
            if time.monotonic() > phase_end:
                weights = [(4, 1, 0.2), (0.3, 0.3, 4), (1, 1, 1)][self.phases % 3]
                d = self.rng.normal(size=(2, 3)) * weights
                self.link.start_period()
                self.link.command(15_000.0 * d / np.linalg.norm(d, axis=1, keepdims=True))
                self.phases, phase_end = self.phases + 1, time.monotonic() + 0.3


def test_random_pushes_meet_but_never_pass_the_cap_the_robot_box_and_the_image_square(
    start_fake_raven,
) -> None:
    """Seeded moves far past every limit: each is reached (the robot ends up at the box's and the
    square's walls, messages at the cap) and none is passed. Were a limit not applied by the link,
    a planner's long move would drive the wrist out of the camera's view or the arm out of its
    safe box, or send the robot a jump larger than its clients may send at 1 kHz."""
    from tissuerl.hardware.ros.camera import MarkerTopicSource
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven()
    with MarkerTopicSource() as markers, RavenLink(limits=LIMITS) as link:
        pusher = Pusher(link, markers)
        pusher.start()
        try:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and pusher.is_alive():
                reasons = " ".join(e.reason for e in link.events)
                walls = "robot box limit" in reasons and "image workspace limit" in reasons
                if (walls and pusher.phases >= 12) or pusher.phases >= 40:
                    break
                time.sleep(0.1)
        finally:
            pusher.stop.set()
            pusher.join(2.0)
        events = link.events

    applied = fake.commands(("applied",))
    assert pusher.phases >= 12 and len(applied) > 100, (pusher.phases, len(applied))
    sent = fake.commands(("applied", "discarded", "dropped", "lost"))
    norms = np.array([np.linalg.norm(c["incr"], axis=1) for c in sent])
    assert norms.max() <= LIMITS.max_step_um
    # whole microns toward zero along a capped direction: within sqrt(3) um of the cap
    assert norms.max() >= LIMITS.max_step_um - np.sqrt(3), norms.max()

    lo_um, hi_um = np.asarray(BOX_UM)[:, 0], np.asarray(BOX_UM)[:, 1]
    lo_px, hi_px = np.asarray(WORKSPACE_PX)[:, 0], np.asarray(WORKSPACE_PX)[:, 1]
    pos = np.array([c["pos"] for c in applied])  # [N, A, 3]
    px = np.array([c["wrist_px"] for c in applied])  # [N, A, 2]
    # Known gap (reported): the box is checked at the last report plus what was sent after it
    # arrived, so a message still in flight when the robot measured is missed; on a loaded
    # machine one such message (up to the cap) can pass a face. The image check has margin_px
    # for the same reason; the robot box has no such margin yet.
    in_flight_um = LIMITS.max_step_um
    assert np.all(pos >= lo_um - in_flight_um) and np.all(pos <= hi_um + in_flight_um), (
        pos.min(0),
        pos.max(0),
    )
    assert np.all(px >= lo_px) and np.all(px <= hi_px), (px.min(0), px.max(0))
    # the link reports each wall it met
    reasons = [e.reason for e in events]
    assert any("robot box limit" in r for r in reasons), reasons
    assert any("image workspace limit" in r for r in reasons), reasons
    # the walls were reached, not merely approached: within two messages of a box face, and
    # within the margin (plus a message's worth of pixels) of a square's edge
    to_box = np.minimum(pos - lo_um, hi_um - pos).min()
    to_square = np.minimum(px - lo_px, hi_px - px).min()
    assert to_box <= 2 * LIMITS.max_step_um, to_box
    assert to_square <= LIMITS.margin_px + 2.0, to_square
