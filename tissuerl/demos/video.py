"""Demonstration files: a lossless video plus its JSON sidecar, written and read back.

The codec is FFV1 in Matroska (``.mkv``): of what the FFmpeg bundled with OpenCV writes,
FFV1, HuffYUV and PNG-in-AVI decode bit-exactly (checked in ``tests/demos``); FFV1 gives the
smallest files. Exact pixels matter: a lossy codec (MJPEG, MPEG-4) bleeds marker colours into
the background and moves centroids by tenths of a pixel.

Integrity: the sidecar holds the file's size and a checksum of every frame's decoded pixels
(:func:`~tissuerl.demos.metadata.frame_checksum`); reading verifies both. That is needed
because FFmpeg does not fail on a damaged FFV1 stream: a flipped bit in a frame prints
``slice CRC mismatch`` on stderr and the frame decodes anyway, with altered pixels (and,
since frames share the range coder's state within a group of pictures, altered pixels in the
frames after it); a truncated file decodes its whole frames and stops without an error; bytes
appended after the last cluster are ignored. None of these hang (checked in ``tests/demos``),
and the capture is opened with read timeouts all the same.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

import tissuerl
from tissuerl.demos.metadata import (
    DemoError,
    DemoMetadata,
    UnverifiedDemoWarning,
    frame_checksum,
    sidecar_path,
)
from tissuerl.demos.views import StereoInfo
from tissuerl.vision.config import ColorClass
from tissuerl.vision.segmentation import check_frame
from tissuerl.vision.sources import FrameSource

__all__ = ["DEFAULT_SUFFIX", "DemoRecorder", "Demonstration", "record_source"]

DEFAULT_SUFFIX = ".mkv"
_FOURCC = "FFV1"
# OpenCV's FFmpeg interrupt callback: a read that blocks longer than this fails instead.
_TIMEOUT_MS = 30_000


class DemoRecorder:
    """Writes frames to a demonstration video and, on success, its sidecar.

    Frames go to a temporary file in a hidden ``.recording/`` folder beside ``path``;
    :meth:`close` reads the video back, checks every frame against the checksum taken as it
    was written (so an FFmpeg build that is not lossless fails here, not at training time),
    moves it into place and writes the sidecar last, so a crash or an exception inside
    ``with`` leaves no demonstration behind, never a half-written one.

    Args:
        path: The video file to make (``.mkv``).
        fps: Frame rate, frames per second of the recorded time.
        control_period: Seconds between robot commands (a whole number of frames).
        classes: Marker colour classes of the scene.
        layout: Per class, the first frame's ``[N, 2]`` marker positions (labels), pixels.
        targets: Desired tissue-point positions ``[P, 2]``, pixels.
        source: Where the frames come from (``"scripted-sim"``, ``"teleop-sim"``, ``"camera"``).
        extra: Free-form JSON-able details for the sidecar.
        stereo: For a stereo demonstration, its layout and calibration: every frame must
            then be both views side by side (``join_views``), ``2 * view_width`` wide.

    Examples:
        >>> with DemoRecorder("demo.mkv", fps=2.0, control_period=0.5,  # doctest: +SKIP
        ...                   classes=TrackerConfig().classes) as rec:
        ...     for frame in frames:
        ...         rec.write(frame)
        >>> rec.demonstration.metadata.num_frames  # doctest: +SKIP
    """

    def __init__(
        self,
        path: str | Path,
        *,
        fps: float,
        control_period: float,
        classes: tuple[ColorClass, ...],
        layout: Mapping[str, Any] | None = None,
        targets: Any = None,
        source: str = "unknown",
        extra: Mapping[str, Any] | None = None,
        stereo: StereoInfo | None = None,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != DEFAULT_SUFFIX:
            raise ValueError(f"demonstration videos are Matroska files (.mkv), got {self.path}")
        self._meta_args = dict(
            fps=float(fps),
            control_period=float(control_period),
            classes=tuple(classes),
            layout=dict(layout or {}),
            targets=targets,
            source=source,
            tissuerl_version=tissuerl.__version__,
            codec=_FOURCC,
            extra=dict(extra or {}),
        )
        # Validates fps against the control period before anything is written.
        DemoMetadata(width=1, height=1, num_frames=0, **self._meta_args).frames_per_period()
        self._stereo = stereo
        # In a hidden folder beside the target, so that a glob for *.mkv (or a killed
        # process) never offers a half-written video as a demonstration.
        self._partial = self.path.parent / ".recording" / self.path.name
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self._checksums: list[str] = []
        self.frames_written = 0
        self.demonstration: Demonstration | None = None

    def write(self, frame: np.ndarray) -> None:
        """Appends one HxWx3 uint8 RGB frame (all frames must have the first one's size)."""
        frame = check_frame(frame)
        size = (frame.shape[1], frame.shape[0])
        if self._stereo is not None:
            want = (2 * self._stereo.view_width, self._stereo.view_height)
            if size != want:
                raise ValueError(
                    f"a stereo frame holds both {self._stereo.view_width}x"
                    f"{self._stereo.view_height} views side by side ({want[0]}x{want[1]}), "
                    f"got {size[0]}x{size[1]} (join_views(left, right) makes one)"
                )
        if self._writer is None:
            self._partial.parent.mkdir(parents=True, exist_ok=True)
            fourcc = cv2.VideoWriter_fourcc(*_FOURCC)
            self._writer = cv2.VideoWriter(
                str(self._partial), cv2.CAP_FFMPEG, fourcc, self._meta_args["fps"], size
            )
            if not self._writer.isOpened():
                raise DemoError(self.path, "OpenCV's FFmpeg could not open an FFV1 writer")
            self._size = size
        elif size != self._size:
            raise ValueError(f"frame size {size} differs from the recording's {self._size}")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self._checksums.append(frame_checksum(frame))
        self.frames_written += 1

    def close(self) -> Demonstration:
        """Finishes and verifies the video, writes the sidecar and returns the demonstration.

        Raises:
            DemoError: the video does not read back as written (nothing is left behind).
        """
        if self.demonstration is not None:
            return self.demonstration
        meta = self._finish()
        self._move_into_place()
        meta.write(sidecar_path(self.path))
        self.demonstration = Demonstration(self.path, meta)
        return self.demonstration

    def _finish(self) -> DemoMetadata:
        """Closes the temporary video and reads it back against its checksums; returns the
        metadata it would have (a :class:`~tissuerl.demos.StereoRecorder` finishes both views
        before it moves either into place)."""
        if self._writer is None:
            raise DemoError(self.path, "no frames were recorded")
        self._writer.release()
        self._writer = None
        meta = DemoMetadata(
            width=self._size[0],
            height=self._size[1],
            num_frames=self.frames_written,
            file_bytes=self._partial.stat().st_size,
            frame_checksums=tuple(self._checksums),
            stereo=self._stereo,
            **self._meta_args,
        )
        try:
            for _ in Demonstration(self._partial, meta).frames():
                pass
        except DemoError as exc:
            self.abort()
            raise DemoError(
                self.path,
                f"the recording does not read back as written ({exc.problem}); this "
                "OpenCV/FFmpeg build does not store FFV1 losslessly",
            ) from exc
        return meta

    def _move_into_place(self) -> None:
        os.replace(self._partial, self.path)
        self._remove_folder()

    def abort(self) -> None:
        """Drops everything recorded so far."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._partial.unlink(missing_ok=True)
        self._remove_folder()

    def _remove_folder(self) -> None:
        with contextlib.suppress(OSError):  # another recording may still use it
            self._partial.parent.rmdir()

    def __enter__(self) -> DemoRecorder:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def record_source(
    source: FrameSource,
    path: str | Path,
    *,
    control_period: float,
    classes: tuple[ColorClass, ...],
    max_frames: int | None = None,
    source_name: str | None = None,
    **kwargs: Any,
) -> Demonstration:
    """Records any frame source (a simulated camera, the robot's camera) as a demonstration.

    Args:
        source: Frames and their rate (``source.fps``).
        path: Video file to make (``.mkv``).
        control_period: Seconds between robot commands.
        classes: Marker colour classes.
        max_frames: Stop after this many frames (None: until the source ends).
        source_name: The sidecar's ``source`` (default: the source's class name).
        **kwargs: ``layout``, ``targets``, ``extra`` for the sidecar.

    Returns:
        The recorded demonstration.
    """
    with DemoRecorder(
        path,
        fps=source.fps,
        control_period=control_period,
        classes=classes,
        source=source_name or type(source).__name__,
        **kwargs,
    ) as rec:
        while max_frames is None or rec.frames_written < max_frames:
            frame = source.read()
            if frame is None:
                break
            rec.write(frame)
    return rec.demonstration


class Demonstration:
    """A recorded demonstration: a video file and its sidecar.

    Args:
        path: The video file (its sidecar is ``path + ".json"``).
        metadata: The sidecar's content; read from disk when None.

    Raises:
        DemoError: the video or its sidecar is missing or unreadable.

    Examples:
        >>> demo = Demonstration("demos/demo_000.mkv")  # doctest: +SKIP
        >>> demo.metadata.fps, demo.metadata.num_frames  # doctest: +SKIP
        (2.0, 61)
        >>> frames = list(demo.frames())  # doctest: +SKIP
    """

    def __init__(self, path: str | Path, metadata: DemoMetadata | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DemoError(self.path, "no such file")
        self.metadata = (
            metadata
            if metadata is not None
            else DemoMetadata.read(sidecar_path(self.path), video=self.path)
        )

    def __repr__(self) -> str:
        m = self.metadata
        return (
            f"Demonstration({str(self.path)!r}, {m.num_frames} frames, {m.width}x{m.height}, "
            f"{m.fps:g} fps, control period {m.control_period:g} s, source {m.source!r})"
        )

    def _open(self) -> cv2.VideoCapture:
        timeouts = [
            cv2.CAP_PROP_OPEN_TIMEOUT_MSEC,
            _TIMEOUT_MS,
            cv2.CAP_PROP_READ_TIMEOUT_MSEC,
            _TIMEOUT_MS,
        ]
        cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, timeouts)
        if not cap.isOpened():
            cap.release()
            raise DemoError(self.path, "unreadable video: OpenCV's FFmpeg cannot open it")
        return cap

    def probe(self) -> tuple[int, int, int, float]:
        """``(frames, width, height, fps)`` as the container says, without decoding (the
        frame count is its estimate, from the duration)."""
        cap = self._open()
        try:
            props = (cv2.CAP_PROP_FRAME_COUNT, cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT)
            return (*(int(cap.get(p)) for p in props), float(cap.get(cv2.CAP_PROP_FPS)))
        finally:
            cap.release()

    def check(self) -> None:
        """Checks the video against its sidecar (size, frame rate) without decoding it all.

        Raises:
            DemoError: naming the file and the disagreement.
        """
        _, *size, fps = self.probe()
        size = tuple(size)
        m = self.metadata
        if size != (m.width, m.height):
            raise DemoError(
                self.path,
                f"the video is {size[0]}x{size[1]} but its sidecar says {m.width}x{m.height}",
            )
        if not fps > 0 or abs(fps - m.fps) > 1e-3 * m.fps:
            raise DemoError(
                self.path, f"the video runs at {fps:g} fps but its sidecar says {m.fps:g} fps"
            )

    def frames(self) -> Iterator[np.ndarray]:
        """Decodes the frames as HxWx3 uint8 RGB, verified, after :meth:`check`.

        The file's size is checked before decoding and every frame's checksum as it is
        decoded; a sidecar without checksums (format 1) gives an
        :class:`~tissuerl.demos.metadata.UnverifiedDemoWarning` instead.

        Raises:
            DemoError: the video is unreadable, disagrees with the sidecar, has been
                truncated or appended to, holds more or fewer frames than the sidecar's
                ``num_frames``, or a frame's pixels differ from their checksum (the message
                names the first bad frame).
        """
        self.check()
        m = self.metadata
        sums = m.frame_checksums
        if sums is None:
            warnings.warn(
                f"{self.path}: recorded without frame checksums (sidecar format 1), so damage "
                "to it cannot be detected; re-record it to protect it",
                UnverifiedDemoWarning,
                stacklevel=2,
            )
        else:
            size = self.path.stat().st_size
            if size != m.file_bytes:
                raise DemoError(
                    self.path,
                    f"the file is {size} bytes but was recorded as {m.file_bytes} (truncated, "
                    "or data appended): copy it again from the original",
                )
        cap = self._open()
        count = 0
        try:
            while True:
                ok, bgr = cap.read()
                if not ok or bgr is None:
                    break
                if count >= m.num_frames:
                    raise DemoError(
                        self.path, f"the video holds more frames than the sidecar's {m.num_frames}"
                    )
                rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                if sums is not None and frame_checksum(rgb) != sums[count]:
                    raise DemoError(
                        self.path,
                        f"damaged video or sidecar: frame {count} (of {m.num_frames}) does not "
                        f"match its checksum in {sidecar_path(self.path).name}; copy both files "
                        "again from the original",
                    )
                count += 1
                yield rgb
        finally:
            cap.release()
        if count < m.num_frames:
            raise DemoError(
                self.path,
                f"truncated or corrupt video: decoded {count} of the sidecar's "
                f"{m.num_frames} frames",
            )
