"""Demonstrations in ROS 1 bag files: an image topic, read and written with ``rosbags``.

No ROS install is needed: ``rosbags`` parses the bag format and its type store knows
``sensor_msgs/msg/Image``. A bag demonstration has a sidecar beside it (``run.bag.json``,
the same content as a video's) for what the bag does not say: the control period, marker
classes, first-frame layout and targets; :func:`write_sidecar_for_bag` makes one for a bag
recorded on the robot. The frame rate is taken from the message timestamps, which must be
evenly spaced.

Integrity: the ROS 1 bag format (v2.0) has no checksums of its own; ``rosbags`` checks only
its structure (header, record op codes, chunk and index records), and a flipped bit inside an
image's data passes it. So the sidecar seals the bag as the video's sidecar seals a video:
the bag's size in bytes and a checksum of every image's decoded pixels, written by
:func:`write_sidecar_for_bag` (or carried over from the video by :func:`demo_to_bag`) and
verified on reading, with the image count and rate. A bag can only be sealed once it exists:
damage done before its sidecar was written (on the robot's disk, in transfer before sealing)
cannot be told from the scene.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.demos.metadata import (
    DemoError,
    DemoMetadata,
    UnverifiedDemoWarning,
    frame_checksum,
    sidecar_path,
)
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


def write_sidecar_for_bag(
    path: str | Path, metadata: DemoMetadata, *, topic: str | None = None
) -> Path:
    """Writes the sidecar of a bag (``path + ".json"``), sealing the bag as it is now.

    The sidecar records the bag's size and the checksum of every image on the topic (and
    the topic in ``extra["topic"]``), so later damage is caught on loading. If ``metadata``
    already holds checksums (a bag made from a verified video), the bag's images are checked
    against them instead of trusted.

    Args:
        path: The ``.bag`` file.
        metadata: Everything the bag does not say; ``fps``, ``width``, ``height`` and
            ``num_frames`` must match the bag.
        topic: The image topic; default: ``metadata.extra["topic"]``, else the bag's only
            image topic.

    Returns:
        The sidecar's path.

    Raises:
        DemoError: the bag is unreadable or disagrees with ``metadata``.
    """
    path = Path(path)
    if not path.is_file():
        raise DemoError(path, "no such file")
    size = path.stat().st_size
    if metadata.verifiable:
        metadata = metadata.with_(file_bytes=size)
    bag = BagDemonstration(path, topic=topic, metadata=metadata)
    if metadata.verifiable:
        sums = metadata.frame_checksums
        for _ in bag.frames():  # raises at the first image that differs
            pass
    else:
        with warnings.catch_warnings():  # what is being sealed is unverified by definition
            warnings.simplefilter("ignore", UnverifiedDemoWarning)
            sums = tuple(frame_checksum(image) for image in bag.frames())
    extra = {**metadata.extra, "topic": bag.topic}
    sealed = metadata.with_(file_bytes=size, frame_checksums=sums, extra=extra)
    return sealed.write(sidecar_path(path))


def demo_to_bag(video: str | Path, bag: str | Path, *, topic: str = DEFAULT_TOPIC) -> Path:
    """Converts a video demonstration into a bag demonstration (bag plus sidecar).

    The video's frames are verified as they are read, and the bag's sidecar carries their
    checksums over (a video without checksums gives a bag without them, with a warning).
    """
    from tissuerl.demos.video import Demonstration

    demo = Demonstration(video)
    write_bag(bag, demo.frames(), demo.metadata.fps, topic=topic)
    meta = demo.metadata.with_(extra={**demo.metadata.extra, "topic": topic, "from": str(video)})
    if meta.verifiable:
        write_sidecar_for_bag(bag, meta, topic=topic)
    else:
        meta.write(sidecar_path(bag))  # nothing verified to seal it with
    return Path(bag)


class BagDemonstration:
    """A demonstration stored as an image topic in a ROS 1 bag, with its sidecar.

    Args:
        path: The ``.bag`` file.
        topic: The image topic; default: the sidecar's ``extra["topic"]``, else the only
            ``sensor_msgs/Image`` topic in the bag.
        metadata: The sidecar's content; read from disk when None.

    Raises:
        DemoError: the bag or its sidecar is missing or unreadable, the topic is absent, or
            the bag disagrees with the sidecar (file size, image count, size, frame rate;
            while reading :meth:`frames`, an image's checksum).

    Examples:
        >>> demo = BagDemonstration("run.bag")  # doctest: +SKIP
        >>> frames = list(demo.frames())  # doctest: +SKIP
    """

    def __init__(
        self, path: str | Path, *, topic: str | None = None, metadata: DemoMetadata | None = None
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DemoError(self.path, "no such file")
        self.metadata = (
            metadata
            if metadata is not None
            else DemoMetadata.read(sidecar_path(self.path), video=self.path)
        )
        self.topic = topic or self.metadata.extra.get("topic")
        self._stamps = self._index()
        self.check()
        self._check_size()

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
            size = self._size_problem()  # the likely cause, where it is one
            raise DemoError(
                self.path,
                f"unreadable bag ({type(exc).__name__}: {exc})" + (f"; {size}" if size else ""),
            ) from exc

    def _size_problem(self) -> str | None:
        size = self.path.stat().st_size
        if self.metadata.verifiable and size != self.metadata.file_bytes:
            return (
                f"the file is {size} bytes but was recorded as {self.metadata.file_bytes} "
                "(truncated, or data appended): copy it again from the original"
            )
        return None

    def _check_size(self) -> None:
        problem = self._size_problem()
        if problem:
            raise DemoError(self.path, problem)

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
        sums = m.frame_checksums
        if sums is None:
            warnings.warn(
                f"{self.path}: its sidecar has no image checksums (format 1), so damage to "
                "the bag cannot be detected; seal it with write_sidecar_for_bag",
                UnverifiedDemoWarning,
                stacklevel=2,
            )
        i = -1
        with self._reader() as reader:
            conns = self._connections(reader)
            messages = reader.messages(connections=conns)
            while True:
                try:
                    conn, _, raw = next(messages)
                    msg = store.deserialize_ros1(raw, conn.msgtype)
                    i += 1
                    image = decode_image(msg)
                except StopIteration:
                    break
                except ImageEncodingError as exc:
                    raise DemoError(self.path, f"image {i}: {exc}") from exc
                except Exception as exc:  # rosbags' ReaderError, struct and index errors
                    raise DemoError(
                        self.path, f"unreadable bag after image {i} ({type(exc).__name__}: {exc})"
                    ) from exc
                if image.shape[:2] != (m.height, m.width):
                    raise DemoError(
                        self.path,
                        f"image {i} is {image.shape[1]}x{image.shape[0]}, the sidecar says "
                        f"{m.width}x{m.height}",
                    )
                if sums is not None and (i >= len(sums) or frame_checksum(image) != sums[i]):
                    raise DemoError(
                        self.path,
                        f"damaged bag or sidecar: image {i} (of {m.num_frames}) does not match "
                        f"its checksum in {sidecar_path(self.path).name}; copy both files again "
                        "from the original",
                    )
                yield image
        if i + 1 != m.num_frames:
            raise DemoError(
                self.path, f"read {i + 1} images on {self.topic}, the sidecar says {m.num_frames}"
            )
