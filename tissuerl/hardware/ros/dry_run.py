"""A dry run: connect to the robot, check messages, run level and tracking, and move nothing.

Nothing is published on ``/raven_automove`` (not even heartbeats).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tissuerl.hardware.ros.graph import (
    PublisherInfo,
    master_uri,
    probe_publishers,
    topic_subscribers,
)
from tissuerl.hardware.ros.link import (
    RavenConnectionError,
    RavenTopics,
    ensure_node,
    version_mismatch,
)
from tissuerl.hardware.ros.messages import RavenState, RunLevel, load_raven_messages, state_from_msg

__all__ = ["DryRunReport", "dry_run"]


@dataclass(frozen=True)
class DryRunReport:
    """What a dry run found.

    Attributes:
        master_uri: the ROS master asked.
        expected_md5: md5 of the selected ``raven_state`` version.
        publishers: publishers of the state topic with their type and md5.
        automove_subscribers: nodes subscribed to the automove topic.
        state: the first state received, or None.
        wrist_px: tracked wrists, pixels ``[A, 2]``, or None (no tracking asked, or lost).
        problems: what stops a real run, one sentence each; empty when all is well.
    """

    master_uri: str
    expected_md5: str
    publishers: list[PublisherInfo]
    automove_subscribers: list[str]
    state: RavenState | None
    wrist_px: np.ndarray | None
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when nothing stops a real run."""
        return not self.problems

    def summary(self) -> str:
        """Human-readable report, one line per check."""
        level = "none" if self.state is None else RunLevel(self.state.runlevel).name
        wrists = None if self.wrist_px is None else np.round(self.wrist_px, 1).tolist()
        lines = [
            f"ROS master     {self.master_uri}",
            f"raven_state    {[(p.node, p.md5sum) for p in self.publishers]} "
            f"(expected {self.expected_md5})",
            f"raven_automove subscribers {self.automove_subscribers}",
            f"run level      {level}",
            f"positions (um) {None if self.state is None else self.state.pos_um.tolist()}",
            f"wrists (px)    {wrists}",
        ]
        lines += [f"PROBLEM: {p}" for p in self.problems] or ["OK: ready to run"]
        return "\n".join(lines)


def dry_run(
    *,
    state_version: str = "current",
    topics: RavenTopics | None = None,
    measure: Callable[[float, float], tuple[np.ndarray | None, float]] | None = None,
    timeout_s: float = 3.0,
) -> DryRunReport:
    """Check that a real run could start, without commanding the robot.

    Args:
        state_version: ``raven_state`` version to check against.
        topics: topic names.
        measure: optional wrist tracker (see :data:`~tissuerl.hardware.control.servo.WristMeasure`).
        timeout_s: bound on each wait, seconds.

    Returns:
        The report; :attr:`DryRunReport.ok` tells whether a run may start.

    Raises:
        RavenConnectionError: when the ROS master cannot be reached.
    """
    import rospy

    topics = topics or RavenTopics()
    msgs = load_raven_messages(state_version)
    ensure_node()
    problems: list[str] = []
    try:
        pubs = probe_publishers(topics.state, timeout_s=timeout_s)
        subs = topic_subscribers(topics.automove, timeout_s=timeout_s)
    except OSError as exc:
        raise RavenConnectionError(f"ROS master at {master_uri()} unreachable: {exc}") from exc
    expected = msgs.state._md5sum
    if not pubs:
        problems.append(f"no node publishes {topics.state}: is r2_control running?")
    for p in pubs:
        if p.md5sum != expected:
            problems.append(str(version_mismatch(p, expected, state_version)))
    if not subs:
        problems.append(f"nobody subscribes to {topics.automove}: commands would go nowhere")
    state = None
    if pubs and not any(p.md5sum != expected for p in pubs):
        got: list[RavenState] = []
        arrived = threading.Event()

        def on_state(msg: object) -> None:
            got.append(state_from_msg(msg, time.monotonic()))
            arrived.set()

        sub = rospy.Subscriber(topics.state, msgs.state, on_state, queue_size=1)
        try:
            arrived.wait(timeout_s)
        finally:
            sub.unregister()
        state = got[0] if got else None
        if state is None:
            problems.append(f"no message on {topics.state} within {timeout_s:.1f} s")
        elif state.runlevel != RunLevel.PEDAL_DN:
            problems.append(f"run level is {RunLevel(state.runlevel).name}: press the pedal")
    wrist = None
    if measure is not None:
        wrist, _ = measure(time.monotonic(), timeout_s)
        if wrist is None:
            problems.append("wrist tracking failed: check the camera topic and the markers")
    return DryRunReport(master_uri(), expected, pubs, subs, state, wrist, problems)
