"""Frames from a ROS ``sensor_msgs/Image`` topic (a camera driver, or the fake Raven's camera).

Images are decoded by :func:`tissuerl.vision.decode_image` (NumPy, no ``cv_bridge``; re-exported
here). Frames come out as RGB uint8 ``[H, W, 3]``, like the simulator's ``pixels`` and the OpenCV
sources in :mod:`tissuerl.vision`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from tissuerl.vision.images import ImageEncodingError, decode_image

__all__ = [
    "Frame",
    "ImageEncodingError",
    "MarkerTopicSource",
    "RosFrameStream",
    "RosImageSource",
    "clock_pair",
    "decode_image",
    "taken_s",
]


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes:
        image: RGB uint8 ``[H, W, 3]``.
        stamp_s: the message's header stamp, seconds (sender's clock): when the image was taken.
        received_s: ``time.monotonic()`` at arrival, seconds.
        seq: count of frames received by this source.
        captured_s: when the image was taken on this machine's ``time.monotonic()`` clock:
            ``received_s`` less the frame's age at arrival (ROS time minus ``stamp_s``, never
            negative). A frame shows the robot where it was then, not where it was on arrival;
            with a camera on another computer this needs the clocks synchronised (chrony/NTP).
    """

    image: np.ndarray
    stamp_s: float
    received_s: float
    seq: int
    captured_s: float


def taken_s(stamp_s: float, received_s: float, received_ros_s: float) -> float:
    """When a stamped message was taken, on this machine's ``time.monotonic()`` clock, seconds.

    Args:
        stamp_s: the message's header stamp, ROS time, seconds; 0 for an unstamped message,
            which counts as taken on arrival.
        received_s: ``time.monotonic()`` at arrival.
        received_ros_s: ROS time at arrival, read together with ``received_s``.

    Returns:
        ``received_s`` less the message's age at arrival (never negative).

    Examples:
        >>> round(taken_s(100.0, 5.0, 100.02), 9)  # 20 ms old on arrival
        4.98
    """
    age_s = max(received_ros_s - stamp_s, 0.0) if stamp_s > 0 else 0.0
    return received_s - age_s


def clock_pair(ros_now_s: Callable[[], float], reads: int = 3) -> tuple[float, float]:
    """``time.monotonic()`` and ROS time read together, seconds.

    Of ``reads`` tries, the one whose two monotonic reads around the ROS read are closest
    (their midpoint is the monotonic time): a thread preempted between the two clocks, as on
    a loaded machine, would otherwise shift every stamp it converts by milliseconds.

    Examples:
        >>> mono, ros = clock_pair(lambda: time.monotonic() + 100.0)
        >>> abs(ros - mono - 100.0) < 1e-3
        True
    """
    best = (np.inf, 0.0, 0.0)
    for _ in range(reads):
        before = time.monotonic()
        ros_s = ros_now_s()
        after = time.monotonic()
        if after - before < best[0]:
            best = (after - before, 0.5 * (before + after), ros_s)
    return best[1], best[2]


class _TopicSource:
    """Latest-message holder with a blocking wait for one taken after a given time.

    "Taken" is the message's stamp on the monotonic clock (see :func:`taken_s`), so a caller
    that passes back the time of the message it has gets the next one, however late each arrives.
    """

    def __init__(self, topic: str, data_class: Any) -> None:
        import rospy

        from tissuerl.hardware.ros.link import ensure_node

        ensure_node()
        self._ros_now = rospy.Time.now
        self.topic = topic
        self._cond = threading.Condition()
        self._latest: Any = None
        self._sub = rospy.Subscriber(topic, data_class, self._on_msg, queue_size=1, buff_size=2**24)

    def _convert(
        self, msg: Any, received_s: float, received_ros_s: float, seq: int
    ) -> tuple[Any, float]:
        """The item to hold for ``msg`` and when it was taken (monotonic s)."""
        raise NotImplementedError

    def _on_msg(self, msg: Any) -> None:
        # both clocks at arrival, before any decoding, so that a stamp's age is its age on arrival
        now, now_ros = clock_pair(lambda: self._ros_now().to_sec())
        seq = 1 if self._latest is None else self._latest[1] + 1
        item, taken = self._convert(msg, now, now_ros, seq)
        with self._cond:
            self._latest = (item, seq, taken)
            self._cond.notify_all()

    def _wait(self, after_s: float, timeout_s: float) -> Any:
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._latest is not None and self._latest[2] > after_s, timeout_s
            )
            return self._latest[0] if ok else None

    def close(self) -> None:
        """Unsubscribe."""
        self._sub.unregister()

    def __enter__(self):  # noqa: ANN204 - returns the subclass
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RosImageSource(_TopicSource):
    """Frames from a ``sensor_msgs/Image`` topic; keeps only the newest.

    Args:
        topic: image topic, e.g. ``"/camera/image_raw"``.

    Examples:
        >>> with RosImageSource("/camera/image_raw") as camera:  # doctest: +SKIP
        ...     frame = camera.read(timeout_s=1.0)
        ...     frame.image.shape
        (482, 644, 3)
    """

    def __init__(self, topic: str = "/camera/image_raw") -> None:
        from sensor_msgs.msg import Image

        super().__init__(topic, Image)

    def _convert(
        self, msg: Any, received_s: float, received_ros_s: float, seq: int
    ) -> tuple[Frame, float]:
        stamp_s = msg.header.stamp.to_sec()
        captured_s = taken_s(stamp_s, received_s, received_ros_s)
        return Frame(decode_image(msg), stamp_s, received_s, seq, captured_s), captured_s

    def read(self, after_s: float = -np.inf, timeout_s: float = 1.0) -> Frame | None:
        """The newest frame taken after ``after_s`` (monotonic s), or None on timeout.

        "Taken" is the frame's ``captured_s``: pass that of the frame you have to get the next
        one, or ``time.monotonic()`` for one that shows the scene from now on.
        """
        return self._wait(after_s, timeout_s)

    def stream(self, fps: float = 30.0, timeout_s: float = 1.0) -> RosFrameStream:
        """This topic as a :class:`tissuerl.vision.FrameSource` (for ``record_source``)."""
        return RosFrameStream(self, fps=fps, timeout_s=timeout_s)


class RosFrameStream:
    """A :class:`tissuerl.vision.FrameSource` over a :class:`RosImageSource`: each ``read()``
    returns the next new image as an RGB array, and ``None`` (the stream's end) when none comes
    within ``timeout_s``.

    Args:
        camera: the image topic.
        fps: the nominal rate to record at (the camera driver's rate).
        timeout_s: how long ``read()`` waits for a new frame.

    Raises:
        tissuerl.vision.FrameSourceError: when no first frame arrives within ``timeout_s``.

    Examples:
        >>> with RosImageSource() as camera:  # doctest: +SKIP
        ...     demo = record_source(camera.stream(), "cam.mkv", control_period=0.5,
        ...                          classes=default_color_classes(4, 2), max_frames=60)
    """

    def __init__(self, camera: RosImageSource, *, fps: float = 30.0, timeout_s: float = 1.0):
        from tissuerl.vision.sources import FrameSourceError

        self.camera, self.fps, self.timeout_s = camera, float(fps), float(timeout_s)
        first = camera.read(timeout_s=timeout_s)
        if first is None:
            raise FrameSourceError(f"no image on {camera.topic} within {timeout_s:.1f} s")
        self.size = (first.image.shape[1], first.image.shape[0])
        self._pending: Frame | None = first
        self._last_s = first.captured_s

    def read(self) -> np.ndarray | None:
        """The next frame, RGB uint8 ``[H, W, 3]``, or None when the topic went quiet."""
        frame, self._pending = self._pending, None
        if frame is None:
            frame = self.camera.read(self._last_s, self.timeout_s)
            if frame is None:
                return None
        self._last_s = frame.captured_s
        return frame.image

    def close(self) -> None:
        """Leaves the topic to its owner (the :class:`RosImageSource` is not closed)."""

    def __enter__(self) -> RosFrameStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MarkerTopicSource(_TopicSource):
    """Ground-truth wrist pixels from the fake Raven's marker topic (a perfect tracker).

    Args:
        topic: ``geometry_msgs/PolygonStamped`` topic with wrists then tissue points as points
            ``(u, v, 0)``, NaN where occluded, stamped with the exposure of their image.
        num_arms: number of wrists ``A`` at the front of the list.

    The instance is a :data:`~tissuerl.hardware.control.servo.WristMeasure`: call it with
    ``(after_s, timeout_s)``; the time it returns is when the markers were taken (the stamp on
    the monotonic clock, as :attr:`Frame.captured_s`), not when they arrived.
    """

    def __init__(self, topic: str = "/fake_raven/markers", num_arms: int = 2) -> None:
        from geometry_msgs.msg import PolygonStamped

        self.num_arms = num_arms
        super().__init__(topic, PolygonStamped)

    def _convert(
        self, msg: Any, received_s: float, received_ros_s: float, seq: int
    ) -> tuple[tuple[np.ndarray, float], float]:
        uv = np.array([(p.x, p.y) for p in msg.polygon.points], dtype=np.float32).reshape(-1, 2)
        taken = taken_s(msg.header.stamp.to_sec(), received_s, received_ros_s)
        return (uv, taken), taken

    def markers(self, after_s: float = -np.inf, timeout_s: float = 1.0) -> np.ndarray | None:
        """All markers ``[A + P, 2]`` pixels, the newest taken after ``after_s``, or None."""
        item = self._wait(after_s, timeout_s)
        return None if item is None else item[0]

    def __call__(self, after_s: float, timeout_s: float) -> tuple[np.ndarray | None, float]:
        item = self._wait(after_s, timeout_s)
        if item is None:
            return None, time.monotonic()
        markers, captured_s = item
        wrists = markers[: self.num_arms].astype(np.float64)
        return (None if not np.all(np.isfinite(wrists)) else wrists), captured_s
