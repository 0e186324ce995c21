"""Injected faults stop motion, motion resumes once safe, and the link reports why.

Everything is asserted from what the fake Raven logged as received, not from the client's view.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from tissuerl.hardware.control.safety import SafetyLimits

pytestmark = pytest.mark.ros

WORKSPACE_PX = (((172.0, 250.0), (272.0, 350.0)), ((372.0, 250.0), (472.0, 350.0)))
BOX_UM = (((-38_000.0, 4_000.0, -88_000.0), (-22_000.0, 20_000.0, -72_000.0)),) * 2
LIMITS = SafetyLimits(workspace_px=WORKSPACE_PX, robot_box_um=BOX_UM)
#: time the link may take to notice a fault: one state or camera message plus the stale limit
GRACE_S = 0.15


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


def moving(fake, t0: float, t1: float, kinds=("applied", "discarded", "dropped", "lost")) -> list:
    """Received commands with a nonzero increment logged between wall times t0 and t1."""
    return [c for c in fake.commands(kinds) if np.any(c["incr"]) and t0 <= c["t"] <= t1]


def check_fault(fake, link, start: dict, stop: dict, hold_s: float, reason: str, resume_s=0.8):
    """Inject ``start``; hold for ``hold_s``; inject ``stop``; check silence, resumption, report."""
    time.sleep(0.6)
    t_fault = fake.fault(**start)
    time.sleep(hold_s)
    held_reason = link.hold_reason()
    t_clear = fake.fault(**stop) if stop else t_fault + hold_s
    time.sleep(resume_s)
    assert moving(fake, t_fault - 0.6, t_fault, ("applied",)), "no motion before the fault"
    unsafe = moving(fake, t_fault + GRACE_S, t_clear)
    assert not unsafe, f"{len(unsafe)} motion increments received while unsafe"
    assert moving(fake, t_clear, t_clear + resume_s, ("applied",)), "motion did not resume"
    assert any(reason in e.reason for e in link.events), [e.reason for e in link.events]
    return held_reason


def test_estop_mid_move(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"estop": True}, {"reset": True}, 0.6, "run level E_STOP", 1.0)
    assert "E_STOP" in held


def test_pedal_up(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"pedal": "up"}, {"pedal": "down"}, 0.6, "run level PEDAL_UP")
    assert "PEDAL_UP" in held


def test_stale_state(driven) -> None:
    fake, link = driven
    check_fault(fake, link, {"stale_s": 0.6}, {}, 0.6, "robot state stale")


def test_occluded_marker(driven) -> None:
    fake, link = driven
    held = check_fault(fake, link, {"occlude": ["wrist1"]}, {"occlude": []}, 0.6, "tracking lost")
    assert "tracking lost" in held


def test_motion_never_leaves_the_robot_box(driven) -> None:
    fake, link = driven
    time.sleep(1.5)
    applied = fake.commands(("applied",))
    assert applied
    lo, hi = np.asarray(BOX_UM)[:, 0], np.asarray(BOX_UM)[:, 1]
    for c in applied:
        pos = np.asarray(c["pos"])
        assert np.all(pos >= lo) and np.all(pos <= hi)
        assert np.all(np.linalg.norm(c["incr"], axis=1) <= LIMITS.max_step_um)
