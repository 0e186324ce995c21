"""The robot link: a rospy client for the Raven's ``r2_control`` node.

It follows ``/ravenstate`` and sends Cartesian increments on ``/raven_automove`` from a sender
thread paced at ``rate_hz`` (at most 1 kHz). Each message carries whole microns (the robot
truncates with ``int()``; the fractional remainder stays here and goes out later), always the unit
quaternion, and passes the :class:`~tissuerl.hardware.control.SafetyMonitor` first. When idle or
holding, zero-increment heartbeats keep the robot from disengaging (5 s timeout on the robot).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from tissuerl.hardware.control.safety import SafetyInputs, SafetyLimits, SafetyMonitor
from tissuerl.hardware.ros.graph import (
    PublisherInfo,
    master_uri,
    probe_publishers,
    topic_subscribers,
)
from tissuerl.hardware.ros.messages import (
    RavenState,
    RunLevel,
    load_raven_messages,
    make_automove,
    state_from_msg,
    version_for_md5,
)

__all__ = [
    "RavenConnectionError",
    "RavenLink",
    "RavenTopics",
    "RavenVersionError",
    "SafetyEvent",
    "ensure_node",
    "version_mismatch",
]

log = logging.getLogger(__name__)


class RavenConnectionError(RuntimeError):
    """The robot (or its topics) could not be reached in time."""


class RavenVersionError(RavenConnectionError):
    """The robot publishes a ``raven_state`` whose md5 differs from the selected version's."""


@dataclass(frozen=True)
class RavenTopics:
    """Topic names of ``r2_control`` (resolved names)."""

    state: str = "/ravenstate"
    automove: str = "/raven_automove"


@dataclass
class SafetyEvent:
    """A run of refused or reduced messages with the same reason.

    Attributes:
        start_s: ``time.monotonic()`` of the first refusal, seconds.
        end_s: of the last one, seconds.
        reason: why motion was refused or reduced.
        count: messages affected.
    """

    start_s: float
    end_s: float
    reason: str
    count: int = 1


def version_mismatch(publisher: PublisherInfo, expected: str, version: str) -> RavenVersionError:
    """The error for a ``raven_state`` publisher whose md5 is not the selected version's."""
    match = version_for_md5(publisher.md5sum)
    hint = (
        f"choose state_version={match!r}"
        if match
        else "no shipped version matches: add its .msg text to tissuerl/hardware/ros/msg"
    )
    return RavenVersionError(
        f"robot publishes {publisher.type} with md5 {publisher.md5sum} (node {publisher.node}), "
        f"tissuerl expects {expected} (state_version={version!r}): {hint}"
    )


def _whole(um: np.ndarray) -> np.ndarray:
    """Whole microns toward zero, ignoring float round-off (10 x 100.3 is 1003, not 1002)."""
    return np.trunc(np.round(um, 6))


def ensure_node(name: str = "tissuerl") -> None:
    """Initialise this process's ROS node once (rospy allows one ``init_node`` per process).

    Signals are left to Python so that Ctrl-C raises ``KeyboardInterrupt`` and the link's
    context manager can stop the robot cleanly.
    """
    import rospy

    if not rospy.core.is_initialized():
        rospy.init_node(name, anonymous=True, disable_signals=True)


class RavenLink:
    """Client of the Raven's ``r2_control``: state in, paced and checked increments out.

    Args:
        state_version: ``raven_state`` version (``"current"`` or ``"2016"``).
        topics: topic names.
        limits: safety limits checked before every message.
        rate_hz: sender rate, at most 1000 Hz. The default leaves a margin below the robot's
            1 kHz loop: its queue-1 subscriber drops the earlier of two messages that arrive in
            the same millisecond, and Python's sleep jitter makes such pairs common at 1 kHz.
        heartbeat_s: longest gap between messages when idle, seconds.
        connect_timeout_s: bound on every wait in :meth:`connect`, seconds.
        num_arms: number of arms ``A``.
        node_name: name for :func:`ensure_node` when this process has no node yet.

    Examples:
        >>> with RavenLink(limits=SafetyLimits(require_tracking=False)) as link:  # doctest: +SKIP
        ...     link.command(np.array([[500.0, 0, 0], [0, 0, 0]]))  # microns
        ...     link.wait_idle(1.0)
    """

    def __init__(
        self,
        *,
        state_version: str = "current",
        topics: RavenTopics | None = None,
        limits: SafetyLimits | None = None,
        rate_hz: float = 500.0,
        heartbeat_s: float = 0.5,
        connect_timeout_s: float = 3.0,
        num_arms: int = 2,
        node_name: str = "tissuerl",
    ) -> None:
        if not 0 < rate_hz <= 1000:
            raise ValueError(f"rate_hz must be in (0, 1000], got {rate_hz}")
        self.messages = load_raven_messages(state_version)
        self.topics = topics or RavenTopics()
        self.limits = limits or SafetyLimits()
        self.monitor = SafetyMonitor(self.limits, num_arms)
        self.rate_hz = rate_hz
        self.heartbeat_s = heartbeat_s
        self.connect_timeout_s = connect_timeout_s
        self.num_arms = num_arms
        self.node_name = node_name
        self._lock = threading.Condition()
        self._state: RavenState | None = None
        self._disengaged_s = -np.inf  # arrival of the last state not in PEDAL_DN
        self._pending = np.zeros((num_arms, 3))
        self._wrist_px: np.ndarray | None = None
        self._track_s = -np.inf
        self._px_per_um: np.ndarray | None = None
        self._moved_since_track = np.zeros((num_arms, 3))
        self._pos_at_track: np.ndarray | None = None
        self._positions: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=500)
        self._history: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=2000)
        self._events: list[SafetyEvent] = []
        self._seq = 0
        self.sent_messages = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sub: Any = None
        self._pub: Any = None

    # ----------------------------------------------------------------------------- connection
    def _check_version(self) -> bool:
        """True when a publisher with the right md5 exists; raise on a wrong one."""
        expected = self.messages.state._md5sum
        pubs = probe_publishers(self.topics.state, timeout_s=min(1.0, self.connect_timeout_s))
        wrong = [p for p in pubs if p.md5sum != expected]
        if wrong:
            raise version_mismatch(wrong[0], expected, self.messages.state_version)
        return bool(pubs)

    def connect(self) -> RavenState:
        """Check the message version, subscribe, wait for the first state, start sending.

        Returns:
            The first state received.

        Raises:
            RavenVersionError: the robot's ``raven_state`` md5 differs from the selected one.
            RavenConnectionError: no master, no state or no automove subscriber in time.
        """
        import rospy

        ensure_node(self.node_name)
        deadline = time.monotonic() + self.connect_timeout_s
        try:
            while not self._check_version():
                if time.monotonic() > deadline:
                    raise RavenConnectionError(
                        f"no node publishes {self.topics.state} on the ROS master at "
                        f"{master_uri()} after {self.connect_timeout_s:.1f} s: "
                        "is r2_control running?"
                    )
                time.sleep(0.05)
        except OSError as exc:
            raise RavenConnectionError(f"ROS master at {master_uri()} unreachable: {exc}") from exc
        self._sub = rospy.Subscriber(
            self.topics.state, self.messages.state, self._on_state, queue_size=1, tcp_nodelay=True
        )
        with warnings.catch_warnings():
            # queue_size=None publishes synchronously: a message counted as sent reached the
            # socket, so the remainder bookkeeping stays exact (an async queue would drop some).
            warnings.simplefilter("ignore", SyntaxWarning)
            self._pub = rospy.Publisher(
                self.topics.automove, self.messages.automove, queue_size=None
            )
        with self._lock:
            ok = self._lock.wait_for(lambda: self._state is not None, self.connect_timeout_s)
        if not ok:
            self._check_version()  # a publisher that changed version meanwhile
            self.close()
            raise RavenConnectionError(
                f"no message on {self.topics.state} within {self.connect_timeout_s:.1f} s"
            )
        while self._pub.get_num_connections() == 0:
            if time.monotonic() > deadline + self.connect_timeout_s:
                self.close()
                raise RavenConnectionError(
                    f"nobody subscribes to {self.topics.automove} "
                    f"(master lists {topic_subscribers(self.topics.automove)})"
                )
            time.sleep(0.01)
        self._stop.clear()
        self._thread = threading.Thread(target=self._send_loop, name="raven-sender", daemon=True)
        self._thread.start()
        assert self._state is not None
        return self._state

    def close(self) -> None:
        """Stop sending (last message: zero increments), unsubscribe, unpublish."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._pub is not None:
            try:
                self._publish(np.zeros((self.num_arms, 3)))
            except Exception as exc:  # noqa: BLE001 - closing must not fail on a dead connection
                log.debug("final hold message not sent: %s", exc)
            self._pub.unregister()
            self._pub = None
        if self._sub is not None:
            self._sub.unregister()
            self._sub = None

    def __enter__(self) -> RavenLink:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------------------------- inputs
    def _on_state(self, msg: Any) -> None:
        state = state_from_msg(msg, time.monotonic())
        with self._lock:
            self._state = state
            if state.runlevel != RunLevel.PEDAL_DN:
                self._disengaged_s = state.received_s
            self._positions.append((state.received_s, state.pos_um))
            self._lock.notify_all()

    @property
    def state(self) -> RavenState | None:
        """The last ``/ravenstate`` received, or None."""
        return self._state

    def engaged_since(self, t_s: float) -> bool:
        """Whether every state that arrived after ``t_s`` (monotonic s) was in PEDAL_DN.

        False also when the last state is not in PEDAL_DN: motion sent since ``t_s`` may have
        been discarded by the robot (pedal up, E-stop) and refused by the link.
        """
        with self._lock:
            state = self._state
            engaged = state is not None and state.runlevel == RunLevel.PEDAL_DN
            return engaged and self._disengaged_s < t_s

    def positions_um(self) -> np.ndarray | None:
        """Last reported wrist positions, microns ``[A, 3]``, or None."""
        state = self._state
        return None if state is None else state.pos_um[: self.num_arms].copy()

    def positions_at(self, t_s: float) -> np.ndarray | None:
        """Wrist positions (microns ``[A, 3]``) last reported at or before ``t_s`` (monotonic s).

        Pairs an image with the robot position it shows, for refining the image Jacobian.
        """
        with self._lock:
            for received_s, pos in reversed(self._positions):
                if received_s <= t_s:
                    return pos[: self.num_arms].copy()
            return None

    def set_tracking(self, wrist_px: np.ndarray | None, measured_s: float) -> None:
        """Report tracked wrist pixels ``[A, 2]`` measured at ``measured_s`` (monotonic s).

        None (or NaN) means tracking is lost: the link holds until tracking returns.
        """
        with self._lock:
            self._wrist_px = None if wrist_px is None else np.asarray(wrist_px, float).copy()
            self._track_s = measured_s
            self._moved_since_track = self.sent_since_um(measured_s)
            self._pos_at_track = self.positions_at(measured_s)

    def sent_since_um(self, t_s: float) -> np.ndarray:
        """Sum of the increments sent after ``t_s`` (monotonic s), microns ``[A, 3]``."""
        total = np.zeros((self.num_arms, 3))
        with self._lock:
            for t, inc in reversed(self._history):
                if t <= t_s:
                    break
                total += inc
        return total

    def set_image_jacobian(self, px_per_um: np.ndarray) -> None:
        """Image Jacobian per arm, pixels per micron ``[A, 2, 3]``, for the image-space check."""
        with self._lock:
            self._px_per_um = np.asarray(px_per_um, float).copy()

    # ---------------------------------------------------------------------------------- motion
    def command(self, increment_um: np.ndarray) -> None:
        """Replace the motion still to send with ``increment_um`` (microns ``[A, 3]``).

        The sub-micron remainder of earlier motion is kept, so nothing is lost to truncation.
        """
        inc = np.asarray(increment_um, dtype=np.float64).reshape(self.num_arms, 3)
        with self._lock:
            self._pending = inc + (self._pending - _whole(self._pending))

    def move(self, increment_um: np.ndarray) -> None:
        """Add ``increment_um`` (microns ``[A, 3]``) to the motion still to send."""
        inc = np.asarray(increment_um, dtype=np.float64).reshape(self.num_arms, 3)
        with self._lock:
            self._pending = self._pending + inc

    def pending_um(self) -> np.ndarray:
        """Motion not yet sent, microns ``[A, 3]`` (includes the sub-micron remainder)."""
        with self._lock:
            return self._pending.copy()

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until no whole micron is left to send; False on timeout."""
        with self._lock:
            return self._lock.wait_for(lambda: not np.any(_whole(self._pending)), timeout_s)

    def start_period(self) -> None:
        """Start a control period (refills the per-period safety budget)."""
        with self._lock:
            self.monitor.start_period()

    def safety_inputs(self) -> SafetyInputs:
        """What the safety monitor sees now."""
        now = time.monotonic()
        state = self._state
        robot_moved = None
        if state is not None and self._pos_at_track is not None:
            robot_moved = (
                state.pos_um[: self.num_arms]
                - self._pos_at_track
                + self.sent_since_um(state.received_s)
            )
        # The robot box is checked where the arm will be once what was sent after the last
        # report arrives: on a late report the reported position alone lets every message
        # sent meanwhile pass the same face (found by the random-push test under load).
        pos_um = None
        if state is not None:
            pos_um = state.pos_um[: self.num_arms] + self.sent_since_um(state.received_s)
        return SafetyInputs(
            runlevel=None if state is None else int(state.runlevel),
            state_age_s=np.inf if state is None else now - state.received_s,
            pos_um=pos_um,
            wrist_px=self._wrist_px,
            tracking_age_s=now - self._track_s,
            moved_since_track_um=self._moved_since_track,
            robot_moved_since_track_um=robot_moved,
            px_per_um=self._px_per_um,
        )

    def hold_reason(self) -> str | None:
        """Why the link would refuse motion now, or None when motion is allowed."""
        with self._lock:
            return self.monitor.hold_reason(self.safety_inputs())

    @property
    def events(self) -> list[SafetyEvent]:
        """Every refusal so far, grouped into runs with the same reason."""
        with self._lock:
            return [SafetyEvent(e.start_s, e.end_s, e.reason, e.count) for e in self._events]

    def _note(self, reason: str, now: float) -> None:
        last = self._events[-1] if self._events else None
        if last is not None and last.reason == reason and now - last.end_s < 0.5:
            last.end_s, last.count = now, last.count + 1
            return
        self._events.append(SafetyEvent(now, now, reason))
        log.warning("raven: motion refused or reduced: %s", reason)

    def _publish(self, increment_um: np.ndarray) -> None:
        import rospy

        self._seq += 1
        self._pub.publish(make_automove(self.messages, increment_um, self._seq, rospy.Time.now()))
        self.sent_messages += 1

    def _tick(self, now: float) -> np.ndarray | None:
        """Decide this tick's message (whole microns) or None; updates the bookkeeping."""
        with self._lock:
            norm = np.linalg.norm(self._pending, axis=1, keepdims=True)
            scale = np.minimum(1.0, self.limits.max_step_um / np.maximum(norm, 1e-12))
            wanted = _whole(self._pending * scale)
            if not np.any(wanted):
                return None
            allowed, reason = self.monitor.check(wanted, self.safety_inputs())
            sent = np.trunc(allowed)
            self._pending -= sent
            if reason is not None:
                self._note(reason, now)
                # refused motion is dropped, never replayed when it becomes safe again
                self._pending[np.any(sent != wanted, axis=1)] = 0.0
            self._history.append((now, sent))
            self._moved_since_track += sent
            self._lock.notify_all()
            return sent

    def _send_loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        last_sent = -np.inf
        while not self._stop.is_set():
            now = time.monotonic()
            sent = self._tick(now)
            if sent is None and now - last_sent >= self.heartbeat_s:
                sent = np.zeros((self.num_arms, 3))  # heartbeat
            if sent is not None:
                try:
                    self._publish(sent)
                    last_sent = now
                except Exception as exc:  # noqa: BLE001 - keep the thread alive, report once
                    log.error("raven: publishing on %s failed: %s", self.topics.automove, exc)
            # A late tick restarts the schedule, but the next message still waits half a period:
            # two at once reach the same pass of the robot's 1 ms loop, whose queue-1 subscriber
            # keeps the second only (the first one's motion lost, though counted as sent).
            next_t = max(next_t + period, time.monotonic() + period / 2)
            time.sleep(max(0.0, next_t - time.monotonic()))
