"""Annotated frames like the paper's Fig. 6 and Fig. 9, and writing them as PNG or video."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike

from tissuerl.vision.segmentation import check_frame

__all__ = ["VideoWriter", "draw_overlay", "write_png", "write_video"]

# RGB, as the paper draws them: yellow wrists and commanded motion, green tissue points and
# predicted tissue motion, white targets; red marks a point that was not detected.
YELLOW = (255, 230, 0)
GREEN = (0, 230, 0)
WHITE = (255, 255, 255)
RED = (255, 40, 40)

_SHIFT = 4
_ONE = 1 << _SHIFT


def _pts(x: ArrayLike | None) -> np.ndarray | None:
    if x is None:
        return None
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, np.float64).reshape(-1, 2)


def _fx(p: np.ndarray) -> tuple[int, int]:
    return int(round(p[0] * _ONE)), int(round(p[1] * _ONE))


def _label(img: np.ndarray, text: str, org: tuple[int, int], colour, size: float = 0.45):
    """Text with a dark outline, legible on the pink tissue and the grey background."""
    font, aa = cv2.FONT_HERSHEY_SIMPLEX, cv2.LINE_AA
    cv2.putText(img, text, org, font, size, (0, 0, 0), 3, aa)
    cv2.putText(img, text, org, font, size, colour, 1, aa)


def draw_overlay(
    frame: np.ndarray,
    tissue_px: ArrayLike | None = None,
    robot_px: ArrayLike | None = None,
    target_px: ArrayLike | None = None,
    robot_motion: ArrayLike | None = None,
    tissue_motion: ArrayLike | None = None,
    scale: float = 10.0,
    tissue_scale: float = 30.0,
    *,
    tissue_found: ArrayLike | None = None,
    robot_found: ArrayLike | None = None,
    text: str | None = None,
) -> np.ndarray:
    """Draws detected markers, numbered targets and motion arrows on a copy of ``frame``.

    Args:
        frame: HxWx3 uint8 RGB frame (not modified).
        tissue_px: [P, 2] tissue-point positions, pixels (green rings, numbered).
        robot_px: [A, 2] wrist positions, pixels (yellow rings).
        target_px: [P, 2] desired tissue-point positions, pixels (white crosses, numbered).
        robot_motion: [A, 2] commanded wrist displacement, pixels per control period; drawn
            from ``robot_px`` as yellow arrows ``scale`` times longer.
        tissue_motion: [P, 2] predicted tissue-point displacement, pixels per control
            period; drawn from ``tissue_px`` as green arrows ``tissue_scale`` times longer.
        scale: Length factor of robot arrows (the paper: 10).
        tissue_scale: Length factor of tissue arrows (the paper: 30).
        tissue_found: [P] bool; points not found are drawn red.
        robot_found: [A] bool; wrists not found are drawn red.
        text: A line of text for the top-left corner (e.g. the error in px^2).

    Returns:
        The annotated HxWx3 uint8 RGB frame.
    """
    out = check_frame(frame).copy()
    tissue, robot, target = _pts(tissue_px), _pts(robot_px), _pts(target_px)
    aa = cv2.LINE_AA
    if target is not None:
        for i, p in enumerate(target):
            q = (int(round(p[0])), int(round(p[1])))
            cv2.drawMarker(out, q, WHITE, cv2.MARKER_CROSS, 12, 2, aa)
            _label(out, str(i), (q[0] + 6, q[1] + 16), WHITE)
    for pts, found, colour, motion, k, radius, numbered in (
        (tissue, tissue_found, GREEN, tissue_motion, tissue_scale, 10, True),
        (robot, robot_found, YELLOW, robot_motion, scale, 12, False),
    ):
        if pts is None:
            continue
        ok = np.ones(len(pts), bool) if found is None else np.asarray(found, bool).reshape(-1)
        mv = _pts(motion)
        for i, p in enumerate(pts):
            if not np.isfinite(p).all():
                continue
            col = colour if ok[i] else RED
            cv2.circle(out, _fx(p), radius * _ONE, col, 2, aa, _SHIFT)
            if numbered:
                _label(out, str(i), (int(p[0]) + radius, int(p[1]) - radius), col)
            if mv is not None and np.isfinite(mv[i]).all() and np.any(mv[i] != 0):
                tip = p + k * mv[i]
                cv2.arrowedLine(out, _fx(p), _fx(tip), colour, 2, aa, _SHIFT, 0.25)
    if text:
        _label(out, text, (8, 20), WHITE, 0.55)
    return out


def write_png(path: str | Path, frame: np.ndarray) -> Path:
    """Writes an RGB frame as PNG (creating folders); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(check_frame(frame), cv2.COLOR_RGB2BGR)):
        raise OSError(f"OpenCV could not write {path}")
    return path


_FOURCC = {".mp4": "mp4v", ".avi": "MJPG"}


class VideoWriter:
    """Writes RGB frames to an ``.mp4`` (MPEG-4 Part 2) or ``.avi`` (Motion JPEG) file.

    The frame size is taken from the first frame; later frames must match it.

    Args:
        path: Output file; its suffix picks the codec.
        fps: Frames per second (2 for one frame per 0.5 s control period).

    Examples:
        >>> with VideoWriter("runs/episode.mp4", fps=2) as video:  # doctest: +SKIP
        ...     video.write(draw_overlay(frame, tissue_px=td["tissue_px"]))
    """

    def __init__(self, path: str | Path, fps: float = 2.0) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in _FOURCC:
            raise ValueError(f"video path must end in .mp4 or .avi, got {self.path.name!r}")
        self.fps = float(fps)
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self.frames_written = 0

    def write(self, frame: np.ndarray) -> None:
        """Appends one HxWx3 uint8 RGB frame."""
        frame = check_frame(frame)
        size = (frame.shape[1], frame.shape[0])
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fourcc = cv2.VideoWriter_fourcc(*_FOURCC[self.path.suffix.lower()])
            self._writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, size)
            if not self._writer.isOpened():
                raise OSError(f"OpenCV could not open a video writer for {self.path}")
            self._size = size
        elif size != self._size:
            raise ValueError(f"frame size {size} differs from the video's {self._size}")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames_written += 1

    def close(self) -> None:
        """Finishes the file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 2.0) -> Path:
    """Writes RGB frames to ``path`` (.mp4 or .avi); returns the path."""
    with VideoWriter(path, fps) as video:
        for frame in frames:
            video.write(frame)
    if video.frames_written == 0:
        raise ValueError("write_video got no frames")
    return video.path
