"""Where frames come from: video files, OpenCV camera devices, a simulated camera.

Every source yields HxWx3 uint8 RGB frames (OpenCV's BGR is converted), so a tracker does
not care which one it reads. The Raven's ROS image topic is another source of the same
protocol (``tissuerl.hardware``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

__all__ = [
    "CameraDeviceSource",
    "FrameSource",
    "FrameSourceError",
    "SimCameraSource",
    "VideoFileSource",
]


class FrameSourceError(RuntimeError):
    """A frame source could not be opened."""


@runtime_checkable
class FrameSource(Protocol):
    """A stream of RGB frames.

    Attributes:
        fps: Nominal frame rate, frames per second.
        size: Frame ``(width, height)``, pixels.
    """

    fps: float
    size: tuple[int, int]

    def read(self) -> np.ndarray | None:
        """The next HxWx3 uint8 RGB frame, or None when the stream has ended."""
        ...

    def close(self) -> None:
        """Releases the device or file."""
        ...

    def __enter__(self) -> FrameSource: ...

    def __exit__(self, *exc: object) -> None: ...


class _Closing:
    """Context-manager and iteration behaviour shared by the sources."""

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self):
        while (frame := self.read()) is not None:
            yield frame

    def close(self) -> None:  # pragma: no cover - overridden
        pass


class _CaptureSource(_Closing):
    def __init__(self, capture: cv2.VideoCapture, what: str, fps: float | None) -> None:
        if not capture.isOpened():
            raise FrameSourceError(f"OpenCV could not open {what}")
        self._cap = capture
        reported = capture.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps if fps is not None else (reported if reported > 0 else 30.0))
        self.size = (
            int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )

    def read(self) -> np.ndarray | None:
        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            return None
        if bgr.ndim == 2:
            return cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        self._cap.release()


class VideoFileSource(_CaptureSource):
    """Frames of a video file (anything OpenCV's FFmpeg backend decodes).

    Args:
        path: The video file.
        fps: Overrides the frame rate stored in the file, frames per second.

    Examples:
        >>> with VideoFileSource("run.mp4") as video:  # doctest: +SKIP
        ...     for frame in video:
        ...         result = tracker.track(frame)
    """

    def __init__(self, path: str | Path, *, fps: float | None = None) -> None:
        path = Path(path)
        if not path.is_file():
            raise FrameSourceError(f"no video file at {path}")
        super().__init__(cv2.VideoCapture(str(path)), f"video file {path}", fps)
        count = self._cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self.num_frames = int(count) if count > 0 else None


class CameraDeviceSource(_CaptureSource):
    """Frames of a camera by OpenCV device index (``/dev/video<index>`` on Linux).

    Args:
        index: Device index.
        size: Requested ``(width, height)``, pixels; the driver may pick another (read
            ``self.size``).
        fps: Requested frame rate, frames per second.
    """

    def __init__(
        self, index: int = 0, *, size: tuple[int, int] | None = None, fps: float | None = None
    ) -> None:
        cap = cv2.VideoCapture(index)
        if cap.isOpened():
            if size is not None:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            if fps is not None:
                cap.set(cv2.CAP_PROP_FPS, fps)
        super().__init__(cap, f"camera device {index}; check that it exists and is free", fps)


class SimCameraSource(_Closing):
    """The camera of a simulated env (or any callable that renders a frame).

    Each :meth:`read` renders the current scene. With ``realtime=True`` it waits until one
    frame period has passed since the previous read, like a camera does.

    Args:
        render: A callable returning an HxWx3 uint8 RGB frame (e.g. an env's render
            method), or an object with a ``render()`` method.
        fps: Frame rate, frames per second.
        realtime: Pace reads at ``fps``.
        max_frames: End the stream after this many frames (None: endless).
    """

    def __init__(
        self,
        render: Callable[[], np.ndarray] | object,
        *,
        fps: float = 30.0,
        realtime: bool = False,
        max_frames: int | None = None,
    ) -> None:
        fn = render if callable(render) else getattr(render, "render", None)
        if fn is None:
            raise TypeError("SimCameraSource needs a callable or an object with .render()")
        self._render = fn
        self.fps = float(fps)
        self.realtime = realtime
        self.max_frames = max_frames
        self._count = 0
        self._last = None
        first = np.asarray(fn())
        self.size = (int(first.shape[1]), int(first.shape[0]))
        self._pending = first

    def read(self) -> np.ndarray | None:
        if self.max_frames is not None and self._count >= self.max_frames:
            return None
        if self.realtime and self._last is not None:
            wait = self._last + 1.0 / self.fps - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._last = time.monotonic()
        frame, self._pending = (
            (self._pending, None) if self._pending is not None else (self._render(), None)
        )
        self._count += 1
        if hasattr(frame, "detach"):
            frame = frame.detach().cpu().numpy()
        return np.ascontiguousarray(frame)

    def close(self) -> None:
        self._render = None
