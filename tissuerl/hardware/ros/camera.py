"""Frames from a ROS ``sensor_msgs/Image`` topic (a camera driver, or the fake Raven's camera),
and stereo pairs from two such topics, paired by their stamps.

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
    "RosStereoSource",
    "StereoFrame",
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


@dataclass(frozen=True)
class StereoFrame:
    """One stereo pair: the left and right images of one exposure (the same header stamp).

    Attributes:
        image: the left view, RGB uint8 ``[H, W, 3]`` (the reference camera, as
            :attr:`Frame.image`).
        right: the right view, RGB uint8 ``[H, W, 3]``.
        stamp_s: the header stamp both images carry, seconds.
        received_s: ``time.monotonic()`` when the later of the two arrived.
        seq: count of pairs completed by this source.
        captured_s: when the pair was taken, on this machine's ``time.monotonic()`` clock (as
            :attr:`Frame.captured_s`).
    """

    image: np.ndarray
    right: np.ndarray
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


class _PairedView(RosImageSource):
    """One view of a stereo pair: a :class:`RosImageSource` that hands each frame on."""

    def __init__(self, topic: str, view: str, on_frame: Callable[[str, Frame], None]) -> None:
        self._view, self._on_frame = view, on_frame
        super().__init__(topic)

    def _convert(
        self, msg: Any, received_s: float, received_ros_s: float, seq: int
    ) -> tuple[Frame, float]:
        frame, taken = super()._convert(msg, received_s, received_ros_s, seq)
        self._on_frame(self._view, frame)
        return frame, taken


class RosStereoSource:
    """Stereo pairs from a left and a right ``sensor_msgs/Image`` topic, paired by stamp.

    A camera driver stamps both views of one exposure alike (a synchronised stereo camera,
    or the fake Raven's 3-D world): a pair is complete when the second image with a stamp
    arrives; images whose partner never comes are dropped. Keeps only the newest pair; its
    :meth:`read` is :meth:`RosImageSource.read`'s, so a pair source stands where a frame
    source does.

    Args:
        left_topic: the left (reference) camera's image topic.
        right_topic: the right camera's image topic.
        keep: unpaired images held per view while their partner is on its way.

    Examples:
        >>> with RosStereoSource() as camera:  # doctest: +SKIP
        ...     pair = camera.read(timeout_s=1.0)
        ...     pair.image.shape, pair.right.shape
        ((482, 644, 3), (482, 644, 3))
    """

    def __init__(
        self,
        left_topic: str = "/camera/left/image_raw",
        right_topic: str = "/camera/right/image_raw",
        *,
        keep: int = 4,
    ) -> None:
        self.topics = (left_topic, right_topic)
        self.topic = f"{left_topic} and {right_topic}"
        self._keep = keep
        self._cond = threading.Condition()
        self._waiting: dict[str, dict[float, Frame]] = {"left": {}, "right": {}}
        self._latest: StereoFrame | None = None
        self._views = [
            _PairedView(left_topic, "left", self._on_frame),
            _PairedView(right_topic, "right", self._on_frame),
        ]

    def _on_frame(self, view: str, frame: Frame) -> None:
        other = "right" if view == "left" else "left"
        with self._cond:
            partner = self._waiting[other].pop(frame.stamp_s, None)
            if partner is None:
                held = self._waiting[view]
                held[frame.stamp_s] = frame
                for stamp in sorted(held)[: max(0, len(held) - self._keep)]:
                    del held[stamp]
                return
            left, right = (frame, partner) if view == "left" else (partner, frame)
            for held in self._waiting.values():  # older images will find no partner now
                for stamp in [t for t in held if t < frame.stamp_s]:
                    del held[stamp]
            seq = 1 if self._latest is None else self._latest.seq + 1
            self._latest = StereoFrame(
                image=left.image,
                right=right.image,
                stamp_s=left.stamp_s,
                received_s=max(left.received_s, right.received_s),
                seq=seq,
                captured_s=left.captured_s,
            )
            self._cond.notify_all()

    def read(self, after_s: float = -np.inf, timeout_s: float = 1.0) -> StereoFrame | None:
        """The newest pair taken after ``after_s`` (monotonic s), or None on timeout."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._latest is not None and self._latest.captured_s > after_s, timeout_s
            )
            return self._latest if ok else None

    def close(self) -> None:
        """Unsubscribe from both topics."""
        for view in self._views:
            view.close()

    def __enter__(self) -> RosStereoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MarkerTopicSource(_TopicSource):
    """Ground-truth wrist pixels from the fake Raven's marker topic (a perfect tracker).

    Args:
        topic: ``geometry_msgs/PolygonStamped`` topic with wrists then tissue points as points
            ``(u, v, 0)``, NaN where occluded, stamped with the exposure of their image (a
            3-D world's: ``(x, y, z)`` mm in the left camera's frame).
        num_arms: number of wrists ``A`` at the front of the list.
        dim: coordinates per marker read from each point: 2 (pixels) or 3 (mm).

    The instance is a :data:`~tissuerl.hardware.control.servo.WristMeasure`: call it with
    ``(after_s, timeout_s)``; the time it returns is when the markers were taken (the stamp on
    the monotonic clock, as :attr:`Frame.captured_s`), not when they arrived.
    """

    def __init__(self, topic: str = "/fake_raven/markers", num_arms: int = 2, dim: int = 2) -> None:
        from geometry_msgs.msg import PolygonStamped

        if dim not in (2, 3):
            raise ValueError(f"MarkerTopicSource.dim must be 2 (pixels) or 3 (mm), got {dim}")
        self.num_arms, self.dim = num_arms, dim
        super().__init__(topic, PolygonStamped)

    def _convert(
        self, msg: Any, received_s: float, received_ros_s: float, seq: int
    ) -> tuple[tuple[np.ndarray, float], float]:
        points = [(p.x, p.y, p.z)[: self.dim] for p in msg.polygon.points]
        uv = np.array(points, dtype=np.float32).reshape(-1, self.dim)
        taken = taken_s(msg.header.stamp.to_sec(), received_s, received_ros_s)
        return (uv, taken), taken

    def markers(self, after_s: float = -np.inf, timeout_s: float = 1.0) -> np.ndarray | None:
        """All markers ``[A + P, D]`` (pixels, or mm), the newest taken after ``after_s``, or
        None."""
        item = self._wait(after_s, timeout_s)
        return None if item is None else item[0]

    def __call__(self, after_s: float, timeout_s: float) -> tuple[np.ndarray | None, float]:
        item = self._wait(after_s, timeout_s)
        if item is None:
            return None, time.monotonic()
        markers, captured_s = item
        wrists = markers[: self.num_arms].astype(np.float64)
        return (None if not np.all(np.isfinite(wrists)) else wrists), captured_s
