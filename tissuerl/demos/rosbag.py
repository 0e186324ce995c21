"""Demonstrations in ROS 1 bag files: an image topic, read and written with ``rosbags``.

No ROS install is needed: ``rosbags`` parses the bag format and its type store knows
``sensor_msgs/msg/Image``. A bag demonstration has a sidecar beside it (``run.bag.json``,
the same content as a video's) for what the bag does not say: the control period, marker
classes, first-frame layout and targets; :func:`write_sidecar_for_bag` makes one for a bag
recorded on the robot. The frame rate is taken from the message timestamps, which must be
evenly spaced.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.demos.metadata import DemoError, DemoMetadata, sidecar_path
from tissuerl.vision.segmentation import check_frame

__all__ = ["BagDemonstration", "demo_to_bag", "write_bag", "write_sidecar_for_bag"]

DEFAULT_TOPIC = "/camera/image_raw"
_IMAGE = "sensor_msgs/msg/Image"


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


def write_bag(
    path: str | Path,
    frames: Iterable[np.ndarray],
    fps: float,
    *,
    topic: str = DEFAULT_TOPIC,
    start_ns: int = 1_000_000_000,
    frame_id: str = "camera",
) -> int:
    """Writes RGB frames as ``sensor_msgs/Image`` (rgb8) messages on ``topic``.

    Message ``i`` is stamped (header and bag time) ``start_ns + i / fps`` seconds.

    Returns:
        The number of frames written.
    """
    from rosbags.rosbag1 import Writer

    store = _typestore()
    image_t = store.types[_IMAGE]
    header_t = store.types["std_msgs/msg/Header"]
    time_t = store.types["builtin_interfaces/msg/Time"]
    path = Path(path)
    path.unlink(missing_ok=True)  # rosbags refuses to overwrite
    count = 0
    with Writer(path) as writer:
        conn = writer.add_connection(topic, _IMAGE, typestore=store)
        for i, frame in enumerate(frames):
            frame = check_frame(frame)
            ns = start_ns + int(round(i * 1e9 / fps))
            h, w = frame.shape[:2]
            msg = image_t(
                header=header_t(
                    seq=i,
                    stamp=time_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                    frame_id=frame_id,
                ),
                height=h,
                width=w,
                encoding="rgb8",
                is_bigendian=0,
                step=w * 3,
                data=np.ascontiguousarray(frame).reshape(-1),
            )
            writer.write(conn, ns, store.serialize_ros1(msg, _IMAGE))
            count += 1
    return count


def write_sidecar_for_bag(path: str | Path, metadata: DemoMetadata) -> Path:
    """Writes the sidecar of a bag (``path + ".json"``); fps and size must match the bag."""
    return metadata.write(sidecar_path(path))


def demo_to_bag(video: str | Path, bag: str | Path, *, topic: str = DEFAULT_TOPIC) -> Path:
    """Converts a video demonstration into a bag demonstration (bag plus sidecar)."""
    from tissuerl.demos.video import Demonstration

    demo = Demonstration(video)
    write_bag(bag, demo.frames(), demo.metadata.fps, topic=topic)
    meta = demo.metadata.with_(extra={**demo.metadata.extra, "topic": topic, "from": str(video)})
    write_sidecar_for_bag(bag, meta)
    return Path(bag)


class BagDemonstration:
    """A demonstration stored as an image topic in a ROS 1 bag, with its sidecar.

    Args:
        path: The ``.bag`` file.
        topic: The image topic; default: the sidecar's ``extra["topic"]``, else the only
            ``sensor_msgs/Image`` topic in the bag.

    Raises:
        DemoError: the bag or its sidecar is missing or unreadable, the topic is absent, or
            the bag disagrees with the sidecar (frame count, size, frame rate).

    Examples:
        >>> demo = BagDemonstration("run.bag")  # doctest: +SKIP
        >>> frames = list(demo.frames())  # doctest: +SKIP
    """

    def __init__(self, path: str | Path, *, topic: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DemoError(self.path, "no such file")
        self.metadata = DemoMetadata.read(sidecar_path(self.path), video=self.path)
        self.topic = topic or self.metadata.extra.get("topic")
        self._stamps = self._index()
        self.check()

    def _reader(self) -> Any:
        from rosbags.rosbag1 import Reader

        return Reader(self.path)

    def _connections(self, reader: Any) -> list[Any]:
        images = [c for c in reader.connections if c.msgtype == _IMAGE]
        if self.topic is not None:
            conns = [c for c in images if c.topic == self.topic]
            if not conns:
                raise DemoError(
                    self.path,
                    f"no sensor_msgs/Image topic {self.topic!r}; image topics: "
                    f"{sorted({c.topic for c in images})}",
                )
            return conns
        topics = sorted({c.topic for c in images})
        if len(topics) != 1:
            raise DemoError(
                self.path, f"name the image topic (topic=...): the bag has {topics or 'none'}"
            )
        self.topic = topics[0]
        return [c for c in images if c.topic == self.topic]

    def _index(self) -> np.ndarray:
        try:
            with self._reader() as reader:
                conns = self._connections(reader)
                return np.array([t for _, t, _ in reader.messages(connections=conns)], np.int64)
        except DemoError:
            raise
        except Exception as exc:  # rosbags raises its own ReaderError and struct errors
            raise DemoError(self.path, f"unreadable bag ({type(exc).__name__}: {exc})") from exc

    def check(self) -> None:
        """Checks frame count and rate against the sidecar (sizes are checked per frame)."""
        m = self.metadata
        n = len(self._stamps)
        if n != m.num_frames:
            raise DemoError(
                self.path,
                f"the bag holds {n} images on {self.topic}, the sidecar says {m.num_frames}",
            )
        if n >= 2:
            dt = np.diff(self._stamps) / 1e9
            median = float(np.median(dt))
            fps = 1.0 / median
            if median <= 0 or np.abs(dt - median).max() > 0.1 * median:
                raise DemoError(
                    self.path, "image timestamps are unevenly spaced (more than 10% of a frame)"
                )
            if abs(fps - m.fps) > 1e-3 * m.fps:
                raise DemoError(
                    self.path, f"images come at {fps:g} fps but the sidecar says {m.fps:g} fps"
                )

    def frames(self) -> Iterator[np.ndarray]:
        """Decodes the images as HxWx3 uint8 RGB."""
        from tissuerl.vision.images import ImageEncodingError, decode_image

        store = _typestore()
        m = self.metadata
        with self._reader() as reader:
            conns = self._connections(reader)
            for i, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
                msg = store.deserialize_ros1(raw, conn.msgtype)
                try:
                    image = decode_image(msg)
                except ImageEncodingError as exc:
                    raise DemoError(self.path, f"image {i}: {exc}") from exc
                if image.shape[:2] != (m.height, m.width):
                    raise DemoError(
                        self.path,
                        f"image {i} is {image.shape[1]}x{image.shape[0]}, the sidecar says "
                        f"{m.width}x{m.height}",
                    )
                yield image
