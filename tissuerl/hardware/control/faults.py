"""Robot faults that stop a run: one exception type per cause, and the limits that define them.

The link (:class:`~tissuerl.hardware.robot.RavenLink`) holds the robot on its own, message by
message, whenever motion is unsafe (short limits, crossed routinely on a loaded machine and
recovered from). A *fault* is the longer condition under which a run cannot go on:
:class:`~tissuerl.hardware.raven_env.RavenEnv` raises one of these from ``step`` (and from
``reset`` and calibration) instead of returning a stale observation. Zero increments keep
going out until then, and the env drops any motion still to send when it raises.

Pure Python: no ROS. Each fault carries ``cause`` (a short stable string for ``summary.json``
and scripts), a message naming what the operator checks, and when it was detected.

Examples:
    >>> fault = RavenEStopped("run level E_STOP")
    >>> fault.cause
    'estop'
    >>> isinstance(fault, RavenFault)
    True
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from tissuerl.hardware.control.safety import RunLevel

__all__ = [
    "FAULT_CAUSES",
    "FAULT_TYPES",
    "FaultLimits",
    "RavenCameraStale",
    "RavenEStopped",
    "RavenFault",
    "RavenPedalTimeout",
    "RavenStateStale",
    "RavenTrackingLost",
    "robot_fault",
]


@dataclass(frozen=True)
class FaultLimits:
    """When a held robot becomes a stopped run.

    Args:
        state_stale_s: no ``/ravenstate`` for longer than this is a dead robot node or a lost
            network, seconds. Well above the link's own hold limit
            (:attr:`~tissuerl.hardware.safety.SafetyLimits.state_timeout_s`), which a loaded
            machine crosses routinely (the fake node has stalled 1.7 s on a 2-core machine
            under load). rospy keeps reconnecting to a dead publisher, so the connection
            gives no earlier sign: a dead node is noticed after this limit.
        camera_stale_s: no camera frame for longer than this is a stopped camera, seconds.
            A step also waits this long for a frame after its move.
        pause_timeout_s: the pedal up (the operator let go) for longer than this ends the
            run, seconds; until then the env pauses and continues when it is down again.

    Examples:
        >>> FaultLimits(pause_timeout_s=60.0).pause_timeout_s
        60.0
    """

    state_stale_s: float = 2.0
    camera_stale_s: float = 2.0
    pause_timeout_s: float = 180.0

    def __post_init__(self) -> None:
        for name in ("state_stale_s", "camera_stale_s", "pause_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FaultLimits.{name} must be positive, got {getattr(self, name)}")


class RavenFault(RuntimeError):
    """A fault that stops a run on the robot (the robot holds: zero increments only).

    Args:
        detail: what was seen, e.g. ``"no /ravenstate for 1.3 s (limit 1.0 s)"``.
        detected_s: ``time.monotonic()`` of the detection, seconds (default: now).

    Attributes:
        cause: short stable name of the cause, for ``summary.json`` (a class attribute).
        check: what the operator checks (a class attribute).
        detail: what was seen.
        detected_s: ``time.monotonic()`` of the detection, seconds.
        wall_s: ``time.time()`` of the detection, seconds (comparable across processes).
        steps_done: steps the env had carried out on the robot before the fault, or None
            (set by :class:`~tissuerl.hardware.raven_env.RavenEnv`).
    """

    cause: ClassVar[str] = "fault"
    title: ClassVar[str] = "robot fault"
    check: ClassVar[str] = "the robot and its console"

    def __init__(self, detail: str, *, detected_s: float | None = None) -> None:
        self.detail = detail
        now_s, now_wall = time.monotonic(), time.time()
        self.detected_s = now_s if detected_s is None else detected_s
        self.wall_s = now_wall - (now_s - self.detected_s)
        self.steps_done: int | None = None
        super().__init__(f"{self.title} ({detail}): check {self.check}")


class RavenEStopped(RavenFault):
    """The robot reports run level E_STOP."""

    cause = "estop"
    title = "robot E-stopped"
    check = (
        "why the E-stop was pressed (the PLC and the E-stop button), then reset and re-home "
        "the robot before starting again"
    )


class RavenStateStale(RavenFault):
    """No ``/ravenstate`` for longer than :attr:`FaultLimits.state_stale_s`."""

    cause = "robot_state_stale"
    title = "robot state stale"
    check = (
        "that r2_control runs on the robot computer (rosnode list; rostopic hz /ravenstate) "
        "and the network to it (cable, ROS_MASTER_URI, ROS_IP)"
    )


class RavenCameraStale(RavenFault):
    """No camera frame for longer than :attr:`FaultLimits.camera_stale_s`."""

    cause = "camera_stale"
    title = "camera stale"
    check = (
        "the camera driver node, its cable and its rate (rostopic hz on the image topic), "
        "and the network to the camera computer"
    )


class RavenTrackingLost(RavenFault):
    """Frames arrive but the tracker lost a marker beyond its bridge (``max_misses`` frames)."""

    cause = "tracking_lost"
    title = "tracking lost"
    check = (
        "that no instrument, hand, fluid or glare covers a marker, that every marker is in "
        "the camera's view, and the lighting"
    )


class RavenPedalTimeout(RavenFault):
    """The pedal stayed up (run level PEDAL_UP) for longer than the pause timeout."""

    cause = "pedal_timeout"
    title = "pedal up too long"
    check = (
        "that the operator is at the console: press the pedal within --pause-timeout "
        "seconds of letting go, or start with a longer --pause-timeout"
    )


#: The fault types, in the order the env checks them (pedal up is a pause before it is one).
FAULT_TYPES: tuple[type[RavenFault], ...] = (
    RavenEStopped,
    RavenStateStale,
    RavenCameraStale,
    RavenTrackingLost,
    RavenPedalTimeout,
)
#: Every cause a run can be aborted with (``summary.json``'s ``"aborted"``).
FAULT_CAUSES = tuple(c.cause for c in FAULT_TYPES)


def robot_fault(runlevel: int | None, state_age_s: float, limits: FaultLimits) -> RavenFault | None:
    """The robot-side fault, if any: E-stop first, then robot state stale beyond the limit.

    Args:
        runlevel: the robot's last reported run level (0 E_STOP), None before any state.
        state_age_s: seconds since the last ``/ravenstate`` arrived (inf before the first).
        limits: the fault limits.

    Returns:
        A fault to raise, or None (pedal up is no fault: the caller pauses).

    Examples:
        >>> robot_fault(3, 0.002, FaultLimits()) is None
        True
        >>> robot_fault(3, 2.5, FaultLimits(state_stale_s=1.0)).cause
        'robot_state_stale'
    """
    # A stale E_STOP is still an E-stop: the last word of the robot was that it stopped.
    if runlevel is not None and runlevel == RunLevel.E_STOP:
        return RavenEStopped("the robot reports run level E_STOP")
    if not state_age_s <= limits.state_stale_s:
        return RavenStateStale(
            f"no /ravenstate for {state_age_s:.1f} s (limit {limits.state_stale_s:.1f} s)"
        )
    return None
