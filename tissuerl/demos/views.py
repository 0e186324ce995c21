"""The stereo part of a demonstration: how the views are stored, and which calibration.

A stereo demonstration is stored in one of two layouts (:data:`LAYOUTS`):

- ``"side_by_side"``: one lossless video whose every frame holds the left and right views
  side by side (``left | right``, so ``2 W x H`` for ``W x H`` views), sidecar format 3;
- ``"two_files"``: one lossless ``W x H`` video per view (``X.left.mkv``, ``X.right.mkv``
  for the demonstration ``X.mkv``, :func:`view_paths`), the same number of frames at the same
  rate, frame ``i`` of each taken together; its sidecar ``X.mkv.json`` (format 4) names both
  files with their sizes and per-frame checksums (:class:`ViewFile`).

The sidecar holds the 2-D sidecar's fields (frame rate, control period, colour classes, ...;
``width`` and ``height`` are the pair's, ``2 W x H``, in either layout) plus a ``"stereo"``
object, :class:`StereoInfo`: the layout, each view's size, the view files (two-file layout),
the stereo calibration (embedded as :meth:`~tissuerl.vision.StereoCalibration.to_dict`,
and/or the path of a file saved by :meth:`~tissuerl.vision.StereoCalibration.save`) with a
checksum of it, the frame and unit of positions (``"camera"``, mm), the task, the first
frame's marker positions (which label the tracks) and the targets, in mm.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.vision.calibration import CalibrationError, StereoCalibration

__all__ = [
    "LAYOUTS",
    "VIEWS",
    "StereoInfo",
    "ViewFile",
    "calibration_checksum",
    "join_views",
    "split_views",
    "view_of",
    "view_paths",
]

#: How the views are stored: ``left | right`` in one video, or one video per view.
LAYOUTS = ("side_by_side", "two_files")
#: The views of a stereo pair, in order.
VIEWS = ("left", "right")


def view_paths(path: str | Path) -> dict[str, Path]:
    """The view files of the two-file demonstration ``path``: ``X.mkv`` -> ``X.left.mkv``,
    ``X.right.mkv`` (its sidecar stays ``X.mkv.json``)."""
    path = Path(path)
    return {v: path.with_name(f"{path.stem}.{v}{path.suffix}") for v in VIEWS}


def view_of(path: str | Path) -> tuple[Path, str] | None:
    """``(demonstration, view)`` if ``path`` is named as a view file (:func:`view_paths`)."""
    path = Path(path)
    stem, dot, view = path.stem.rpartition(".")
    if not dot or view not in VIEWS:
        return None
    return path.with_name(stem + path.suffix), view


def _beside(file: str, sidecar: str | Path | None) -> Path:
    """A path named in a sidecar: relative to the sidecar's folder unless absolute."""
    path = Path(file)
    return path if path.is_absolute() or sidecar is None else Path(sidecar).parent / path


@dataclasses.dataclass(frozen=True)
class ViewFile:
    """One view's video of a two-file stereo demonstration, as its sidecar names it.

    Args:
        file: The video, relative to the sidecar's folder unless absolute.
        file_bytes: Its size, bytes.
        frame_checksums: Per frame, :func:`~tissuerl.demos.frame_checksum` of the view's
            decoded pixels (``W x H``).
    """

    file: str
    file_bytes: int
    frame_checksums: tuple[str, ...] = dataclasses.field(repr=False)

    def __post_init__(self) -> None:
        if not self.file or self.file_bytes < 1:
            raise ValueError("ViewFile needs a file name and file_bytes >= 1")
        object.__setattr__(self, "frame_checksums", tuple(self.frame_checksums))

    def to_dict(self) -> dict[str, Any]:
        """The sidecar's ``stereo.views.<view>`` object (as the top level's integrity fields)."""
        from tissuerl.demos.schema import CHECKSUM_ALGORITHM  # the schema imports this module

        return {
            "file": self.file,
            "file_bytes": self.file_bytes,
            "checksums": {"algorithm": CHECKSUM_ALGORITHM, "frames": list(self.frame_checksums)},
        }


def calibration_checksum(calibration: StereoCalibration) -> str:
    """``blake2b-128`` (hex) of a calibration's canonical JSON (:meth:`to_dict`, sorted keys).

    JSON keeps every float exactly, so a calibration read back from a sidecar or a ``.json``
    file has the checksum it was recorded with, and any changed number changes it.
    """
    text = json.dumps(calibration.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def join_views(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """One ``H x 2W x 3`` frame of two ``H x W x 3`` views, ``left | right``."""
    if left.shape != right.shape:
        raise ValueError(f"the views differ in shape: left {left.shape}, right {right.shape}")
    return np.ascontiguousarray(np.concatenate([left, right], axis=1))


def split_views(frame: np.ndarray, view_width: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``(left, right)`` views of a side-by-side frame whose views are ``view_width`` wide."""
    if frame.shape[1] != 2 * view_width:
        raise ValueError(
            f"a side-by-side frame of {view_width}-pixel views is {2 * view_width} wide, "
            f"got {frame.shape[1]}"
        )
    return frame[:, :view_width], frame[:, view_width:]


def _mm(x: Any) -> tuple[tuple[float, float, float], ...]:
    a = np.asarray(x, np.float64).reshape(-1, 3)
    return tuple((float(p[0]), float(p[1]), float(p[2])) for p in a)


@dataclasses.dataclass(frozen=True, eq=False)
class StereoInfo:
    """The ``"stereo"`` object of a stereo demonstration's sidecar.

    Args:
        view_width: Width of each view, pixels (a pair, and a side-by-side video, is twice as
            wide).
        view_height: Height of each view (and of the pair), pixels.
        calibration: The stereo calibration, embedded; None if only ``calibration_file``.
        calibration_file: Path of the calibration (saved by ``StereoCalibration.save``),
            relative to the sidecar's folder unless absolute; None if only embedded.
        calibration_checksum: :func:`calibration_checksum` of the calibration; loading
            verifies the embedded one and the file against it. Computed when omitted (an
            embedded calibration is needed then).
        layout: How the views are stored (:data:`LAYOUTS`).
        views: For ``"two_files"``, each view's file (``{"left": ViewFile, "right": ...}``,
            their checksums as many as the demonstration's frames); None for
            ``"side_by_side"``.
        frame: Frame of the positions (``"camera"``: the left camera's OpenCV frame).
        unit: Unit of the positions (``"mm"``).
        task: Registered task the demonstration shows (``"tissue3d"``), or None.
        layout_mm: Per colour class name, the ``[N, 3]`` marker positions on the first
            frame, mm: they start the stereo tracker and fix the labels.
        targets_mm: The tissue points' targets ``[P, 3]``, mm, or None.

    Raises:
        ValueError: a size is not positive, the layout, frame or unit is unknown, the view
            files do not fit the layout (two distinct files, as many frames each, for
            ``"two_files"``; none otherwise), neither calibration nor file is given, or the
            calibration's image size is not the views'.
    """

    view_width: int
    view_height: int
    calibration: StereoCalibration | None = None
    calibration_file: str | None = None
    calibration_checksum: str | None = None
    layout: str = "side_by_side"
    views: Mapping[str, ViewFile] | None = None
    frame: str = "camera"
    unit: str = "mm"
    task: str | None = None
    layout_mm: Mapping[str, tuple[tuple[float, float, float], ...]] = dataclasses.field(
        default_factory=dict
    )
    targets_mm: tuple[tuple[float, float, float], ...] | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        if self.view_width < 1 or self.view_height < 1:
            raise ValueError("StereoInfo needs view_width, view_height >= 1")
        if self.layout not in LAYOUTS:
            raise ValueError(
                f"unknown stereo layout {self.layout!r}; this tissuerl reads {LAYOUTS}"
            )
        self._check_views()
        if (self.frame, self.unit) != ("camera", "mm"):
            raise ValueError(
                f"stereo positions are in the 'camera' frame in 'mm', got {self.frame!r} in "
                f"{self.unit!r}"
            )
        if self.calibration is None and self.calibration_file is None:
            raise ValueError("StereoInfo needs an embedded calibration, a calibration_file or both")
        if self.calibration is not None:
            size = tuple(self.calibration.image_size)
            if size != (self.view_width, self.view_height):
                raise ValueError(
                    f"the calibration is for {size[0]}x{size[1]} images but the views are "
                    f"{self.view_width}x{self.view_height}"
                )
            digest = calibration_checksum(self.calibration)
            if self.calibration_checksum is None:
                put(self, "calibration_checksum", digest)
            elif self.calibration_checksum != digest:
                raise ValueError(
                    "the embedded calibration does not match its calibration_checksum: the "
                    "sidecar was edited or damaged; copy it again from the original (or "
                    "re-record the demonstration with the right calibration)"
                )
        elif self.calibration_checksum is None:
            raise ValueError("StereoInfo with only a calibration_file needs its checksum")
        put(self, "layout_mm", {k: _mm(v) for k, v in dict(self.layout_mm).items()})
        if self.targets_mm is not None:
            put(self, "targets_mm", _mm(self.targets_mm))

    def _check_views(self) -> None:
        if self.layout != "two_files":
            if self.views is not None:
                raise ValueError(f"a {self.layout!r} stereo demonstration has no view files")
            return
        views = dict(self.views or {})
        if sorted(views) != sorted(VIEWS):
            raise ValueError(f"a two-file stereo demonstration names a file per view {VIEWS}")
        views = {v: views[v] for v in VIEWS}
        left, right = views["left"], views["right"]
        if left.file == right.file:
            raise ValueError(f"both views name the same file {left.file!r}")
        if len(left.frame_checksums) != len(right.frame_checksums):
            raise ValueError(
                f"the view files differ in length: left {len(left.frame_checksums)} frames, "
                f"right {len(right.frame_checksums)}; a stereo pair's files match frame for frame"
            )
        object.__setattr__(self, "views", views)

    def view_file(self, view: str, sidecar: str | Path | None = None) -> Path:
        """The path of a view's file (two-file layout), against the sidecar's folder."""
        if self.views is None:
            raise ValueError(f"a {self.layout!r} stereo demonstration has no view files")
        return _beside(self.views[view].file, sidecar)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StereoInfo):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def resolve_calibration(self, sidecar: str | Path | None = None) -> StereoCalibration:
        """The calibration: the embedded one, checked against the named file if there is one.

        Args:
            sidecar: The sidecar's path, against whose folder a relative
                ``calibration_file`` is read.

        Raises:
            CalibrationError: the file is missing or unreadable, or it (or the embedded one)
                does not match ``calibration_checksum``.
        """
        cal = self.calibration
        if self.calibration_file is not None:
            path = _beside(self.calibration_file, sidecar)
            from_file = StereoCalibration.load(path)
            if calibration_checksum(from_file) != self.calibration_checksum:
                raise CalibrationError(
                    f"the calibration file {path} is not the one this demonstration was "
                    "recorded with (its checksum differs from the sidecar's "
                    "calibration_checksum); restore that file, or pass the right calibration "
                    "to the loader explicitly"
                )
            cal = cal if cal is not None else from_file
        return cal

    def to_dict(self) -> dict[str, Any]:
        """The sidecar's ``"stereo"`` object (``"views"`` only in the two-file layout, so a
        side-by-side one is as format 3 always wrote it)."""
        views = (
            {} if self.views is None else {"views": {v: f.to_dict() for v, f in self.views.items()}}
        )
        return {
            "layout": self.layout,
            "view_width": self.view_width,
            "view_height": self.view_height,
            **views,
            "calibration": None if self.calibration is None else self.calibration.to_dict(),
            "calibration_file": self.calibration_file,
            "calibration_checksum": self.calibration_checksum,
            "frame": self.frame,
            "unit": self.unit,
            "task": self.task,
            "layout_mm": {k: [list(p) for p in v] for k, v in self.layout_mm.items()},
            "targets_mm": None if self.targets_mm is None else [list(p) for p in self.targets_mm],
        }

    def summary(self) -> str:
        """A few lines about the camera (for ``tissuerl-demo inspect``)."""
        lines = [f"stereo: {self.layout}, two {self.view_width}x{self.view_height} views"]
        if self.task:
            lines[0] += f", task {self.task}"
        if self.views is not None:
            lines.append(
                "files: "
                + ", ".join(f"{v} {f.file} ({f.file_bytes} bytes)" for v, f in self.views.items())
            )
        where = []
        if self.calibration is not None:
            where.append("embedded")
        if self.calibration_file is not None:
            where.append(f"file {self.calibration_file}")
        lines.append(f"calibration ({' and '.join(where)}, {self.calibration_checksum})")
        cal = self.calibration
        if cal is not None:
            K = cal.K_left
            lines.append(
                f"  fx {K[0, 0]:.1f} px, fy {K[1, 1]:.1f} px, centre ({K[0, 2]:.1f}, "
                f"{K[1, 2]:.1f}); baseline {cal.baseline_mm:.2f} mm; "
                f"distortion {'yes' if cal.has_distortion else 'none'}"
            )
        lines.append(f"positions: {self.frame} frame, {self.unit}")
        return "\n".join(lines)
