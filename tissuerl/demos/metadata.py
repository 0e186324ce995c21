"""The sidecar of a demonstration: what a learner needs beside the frames, as small JSON.

A demonstration is a video file (``demo.mkv``) and its sidecar (``demo.mkv.json``): frame rate,
control period, image size, marker colour classes and point counts, the first frame's marker
layout (which labels the tracks), the targets, where the frames came from and the tissuerl
version that wrote it; from format 2 on also the video's size in bytes and a checksum of
every frame's decoded pixels, which the loaders verify. Format 3 is a stereo demonstration:
both views side by side in each frame, and a ``"stereo"`` object naming the calibration
(:class:`~tissuerl.demos.views.StereoInfo`); format 4 adds the two-file layout, one video
per view, each named in ``stereo.views`` with its own size and checksums.

Every sidecar is checked against one schema (:func:`check_sidecar`) before anything else
reads it: a JSON value that is not the expected object, a missing or unknown field, a wrong
type, NaN, a negative or an absurdly large number are each a :class:`DemoError` naming the
file and the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.demos.schema import (
    CHECKSUM_ALGORITHM,
    FORMAT_VERSION,
    STEREO_FORMAT_VERSION,
    TWO_FILES_FORMAT_VERSION,
    SidecarFieldError,
    check_sidecar,
    no_duplicate_keys,
)
from tissuerl.demos.views import StereoInfo, view_of
from tissuerl.vision.config import ColorClass, TrackerConfig

__all__ = [
    "CHECKSUM_ALGORITHM",
    "FORMAT_VERSION",
    "STEREO_FORMAT_VERSION",
    "TWO_FILES_FORMAT_VERSION",
    "DemoError",
    "DemoMetadata",
    "SidecarFieldError",
    "UnverifiedDemoWarning",
    "check_sidecar",
    "frame_checksum",
    "sidecar_path",
]


class DemoError(RuntimeError):
    """A demonstration file is missing, unreadable or inconsistent.

    Args:
        path: The file at fault.
        problem: What is wrong and, where possible, what to do about it.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class UnverifiedDemoWarning(UserWarning):
    """A demonstration without per-frame checksums (sidecar format 1) is being read.

    Its frames load as before, but damage to the video cannot be detected. Filter this
    category to silence it for files you trust:
    ``warnings.filterwarnings("ignore", category=UnverifiedDemoWarning)``.
    """


def frame_checksum(frame: np.ndarray) -> str:
    """The checksum of one frame's pixels, as recorded in a sidecar (``blake2b-128``, hex).

    BLAKE2b from the standard library: no dependency, a collision-resistant hash (a flipped
    bit anywhere changes it, and no damage pattern can cancel out as it could in a CRC), and
    at about 1 ms for a 644x482 frame a fraction of what decoding and tracking that frame
    cost. The frame's shape is hashed with its bytes, so the same bytes in another shape
    do not pass.

    Args:
        frame: ``HxWx3`` uint8 RGB, as the loaders decode it.

    Returns:
        32 lowercase hex digits.
    """
    a = np.ascontiguousarray(frame)
    if a.dtype != np.uint8:
        raise TypeError(f"frame_checksum expects uint8 pixels, got {a.dtype}")
    h = hashlib.blake2b(repr(a.shape).encode(), digest_size=16)
    h.update(a.data)
    return h.hexdigest()


def sidecar_path(path: str | Path) -> Path:
    """The sidecar of a video or bag file: the same name with ``.json`` appended."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def _points(x: Any) -> list[list[float]]:
    a = np.asarray(x, np.float64).reshape(-1, 2)
    return [[float(u), float(v)] for u, v in a]


@dataclasses.dataclass(frozen=True)
class DemoMetadata:
    """Everything about a demonstration except its frames.

    Args:
        fps: Frame rate of the video, frames per second of (simulated or real) time.
        control_period: Seconds between robot commands; loading samples a frame every
            ``fps * control_period`` frames.
        width: Frame width, pixels (of a stereo pair, ``2 * view_width``, in either layout).
        height: Frame height, pixels.
        num_frames: Frames in the video.
        classes: Marker colour classes (names, point counts, HSV thresholds) the tracker uses.
        layout: Per class name, the ``[N, 2]`` marker positions on the first frame, pixels,
            which fix the point labels (order); classes left out are labelled in raster order.
        targets: Desired tissue-point positions ``[P, 2]``, pixels, or None if unknown.
        source: Where the frames came from, e.g. ``"scripted-sim"``, ``"teleop-sim"``,
            ``"camera"``, ``"rosbag"``.
        tissuerl_version: Version of tissuerl that wrote the file.
        codec: FourCC of the video codec.
        extra: Free-form JSON-able details (seed, demonstrator settings, ...).
        file_bytes: Size of the video (or bag) file, bytes, as recorded: a truncated file or
            one with data appended fails before decoding. None for format 1 sidecars and
            two-file stereo demonstrations (whose ``stereo.views`` hold each file's).
        frame_checksums: Per frame, :func:`frame_checksum` of its decoded RGB pixels (given
            with ``file_bytes``). None: a sidecar of format 1, written before tissuerl
            recorded checksums; its frames load unverified, with an
            :class:`UnverifiedDemoWarning`.
        stereo: For a stereo demonstration, the layout (both views side by side in each
            frame, format 3 with checksums; or one file per view, format 4, the checksums in
            its ``views``) and the calibration (:class:`~tissuerl.demos.views.StereoInfo`);
            None for a single view.

    Examples:
        >>> meta = DemoMetadata(fps=2.0, control_period=0.5, width=644, height=482,
        ...                     num_frames=81, classes=TrackerConfig().classes)
        >>> meta.frames_per_period()
        1
        >>> DemoMetadata.from_json(meta.to_json()) == meta
        True
    """

    fps: float
    control_period: float
    width: int
    height: int
    num_frames: int
    classes: tuple[ColorClass, ...]
    layout: Mapping[str, tuple[tuple[float, float], ...]] = dataclasses.field(default_factory=dict)
    targets: tuple[tuple[float, float], ...] | None = None
    source: str = "unknown"
    tissuerl_version: str = ""
    codec: str = "FFV1"
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    file_bytes: int | None = None
    frame_checksums: tuple[str, ...] | None = dataclasses.field(default=None, repr=False)
    stereo: StereoInfo | None = None

    def __post_init__(self) -> None:
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise ValueError(f"DemoMetadata.fps must be a positive number, got {self.fps}")
        if not (self.control_period > 0 and math.isfinite(self.control_period)):
            raise ValueError(
                f"DemoMetadata.control_period must be positive, got {self.control_period}"
            )
        if self.width < 1 or self.height < 1 or self.num_frames < 0:
            raise ValueError("DemoMetadata needs width, height >= 1 and num_frames >= 0")
        names = {c.name for c in self.classes}
        layout = {}
        for name, pts in dict(self.layout).items():
            if name not in names:
                raise ValueError(f"DemoMetadata.layout names unknown class {name!r}")
            layout[name] = tuple(tuple(p) for p in _points(pts))
        object.__setattr__(self, "layout", layout)
        if self.targets is not None:
            object.__setattr__(self, "targets", tuple(tuple(p) for p in _points(self.targets)))
        object.__setattr__(self, "classes", tuple(self.classes))
        object.__setattr__(self, "extra", dict(self.extra))
        if (self.file_bytes is None) != (self.frame_checksums is None):
            raise ValueError("DemoMetadata needs file_bytes and frame_checksums together")
        if self.frame_checksums is not None:
            sums = tuple(self.frame_checksums)
            if len(sums) != self.num_frames:
                raise ValueError(
                    f"DemoMetadata has {len(sums)} frame checksums for {self.num_frames} frames"
                )
            object.__setattr__(self, "frame_checksums", sums)
        if self.stereo is not None:
            s = self.stereo
            if s.views is not None:
                if self.frame_checksums is not None:
                    raise ValueError(
                        "DemoMetadata: a two-file stereo demonstration keeps its checksums per "
                        "view file (stereo.views), not in frame_checksums"
                    )
                n = len(s.views["left"].frame_checksums)
                if n != self.num_frames:
                    raise ValueError(
                        f"DemoMetadata has {n} checksums per view file for {self.num_frames} frames"
                    )
            elif self.frame_checksums is None:
                raise ValueError("DemoMetadata: a stereo demonstration needs frame checksums")
            if (self.width, self.height) != (2 * s.view_width, s.view_height):
                raise ValueError(
                    f"DemoMetadata: two {s.view_width}x{s.view_height} views side by side make "
                    f"a {2 * s.view_width}x{s.view_height} frame, not {self.width}x{self.height}"
                )

    @property
    def is_stereo(self) -> bool:
        """Whether the frames hold both views of a stereo camera (sidecar format 3)."""
        return self.stereo is not None

    @property
    def verifiable(self) -> bool:
        """Whether the sidecar holds the file size and per-frame checksums (format 2 on; of
        each view's file in a two-file stereo demonstration)."""
        return self.frame_checksums is not None or self._two_files

    @property
    def _two_files(self) -> bool:
        return self.stereo is not None and self.stereo.views is not None

    def view(self, view: str) -> DemoMetadata:
        """One view's file of a two-file stereo demonstration, as a single-view sidecar
        would describe it (the view's size, file size and checksums), to read it with.

        Raises:
            ValueError: not a two-file stereo demonstration.
        """
        if not self._two_files:
            raise ValueError("DemoMetadata.view is for two-file stereo demonstrations")
        s, f = self.stereo, self.stereo.views[view]
        return self.with_(
            width=s.view_width,
            height=s.view_height,
            file_bytes=f.file_bytes,
            frame_checksums=f.frame_checksums,
            stereo=None,
        )

    # -- derived -----------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        """Length of the video, seconds (frames over frame rate)."""
        return self.num_frames / self.fps

    def frames_per_period(self, control_period: float | None = None) -> int:
        """Frames per control period; raises ``ValueError`` unless it is a whole number."""
        period = self.control_period if control_period is None else control_period
        k = self.fps * period
        if round(k) < 1 or abs(k - round(k)) > 1e-6 * max(1.0, k):
            raise ValueError(
                f"control period {period} s at {self.fps} fps is {k:g} frames; it must be a "
                "whole number of frames (pick a control period that is a multiple of 1/fps)"
            )
        return int(round(k))

    def tracker_config(self, **kwargs: Any) -> TrackerConfig:
        """A tracker configuration with this demonstration's colour classes."""
        return TrackerConfig(classes=self.classes, **kwargs)

    def class_named(self, name: str) -> ColorClass:
        """The colour class called ``name``."""
        for c in self.classes:
            if c.name == name:
                return c
        raise KeyError(
            f"no colour class {name!r}; the sidecar has {[c.name for c in self.classes]}"
        )

    # -- JSON --------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dictionary (the sidecar's content): format 2, or 1 without checksums,
        3 for a stereo demonstration, 4 for one in two files."""
        if self._two_files:
            version = TWO_FILES_FORMAT_VERSION
        elif self.is_stereo:
            version = STEREO_FORMAT_VERSION
        else:
            version = FORMAT_VERSION if self.verifiable else 1
        d = {
            "format_version": version,
            "fps": self.fps,
            "control_period": self.control_period,
            "width": self.width,
            "height": self.height,
            "num_frames": self.num_frames,
            "codec": self.codec,
            "classes": [
                {
                    "name": c.name,
                    "num_points": c.num_points,
                    "hsv_ranges": [[list(lo), list(hi)] for lo, hi in c.hsv_ranges],
                    "min_area_px": c.min_area_px,
                    "max_area_px": c.max_area_px,
                }
                for c in self.classes
            ],
            "layout": {k: [list(p) for p in v] for k, v in self.layout.items()},
            "targets": None if self.targets is None else [list(p) for p in self.targets],
            "source": self.source,
            "tissuerl_version": self.tissuerl_version,
            "extra": dict(self.extra),
        }
        if self._two_files:
            d["file_bytes"] = d["checksums"] = None  # each view file's are in "stereo"
        elif self.verifiable:
            d["file_bytes"] = self.file_bytes
            d["checksums"] = {"algorithm": CHECKSUM_ALGORITHM, "frames": list(self.frame_checksums)}
        if self.is_stereo:
            d["stereo"] = self.stereo.to_dict()
        return d

    def to_json(self) -> str:
        """The sidecar's text."""
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: Any) -> DemoMetadata:
        """Parses a sidecar's JSON value; raises :class:`SidecarFieldError` if it is malformed."""
        try:
            return cls(**check_sidecar(d))
        except SidecarFieldError:
            raise
        except ValueError as exc:  # a cross-field check of __post_init__
            raise SidecarFieldError("(top level)", str(exc)) from exc

    @classmethod
    def from_json(cls, text: str | bytes) -> DemoMetadata:
        """Parses a sidecar's text (duplicate keys are an error, as in :meth:`read`)."""
        return cls.from_dict(json.loads(text, object_pairs_hook=no_duplicate_keys))

    def write(self, path: str | Path) -> Path:
        """Writes the sidecar atomically (a temporary file, then a rename); returns its path."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json(), encoding="utf-8")
        tmp.replace(path)
        return path

    @classmethod
    def read(cls, path: str | Path, *, video: str | Path | None = None) -> DemoMetadata:
        """Reads a sidecar; raises :class:`DemoError` naming the file on any problem.

        Args:
            path: The sidecar file.
            video: The demonstration it belongs to, named in the error if the sidecar is missing.

        Raises:
            DemoError: the sidecar is missing, not JSON, or breaks the schema
                (:func:`check_sidecar`); the message names the file and the field.
        """
        path = Path(path)
        if not path.is_file():
            owner = Path(video) if video is not None else path
            pair = view_of(owner)
            if pair is not None and sidecar_path(pair[0]).is_file():
                raise DemoError(
                    owner,
                    f"the {pair[1]} view of the two-file stereo demonstration {pair[0]}: load "
                    f"that (or its sidecar {sidecar_path(pair[0]).name}), which names both views",
                )
            raise DemoError(
                owner,
                f"no sidecar {path.name} beside it; every demonstration needs one (written by "
                "tissuerl's recorders, or by DemoMetadata(...).write(path))",
            )
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise DemoError(path, f"cannot read the sidecar ({exc.strerror})") from exc
        try:
            return cls.from_json(raw)
        except SidecarFieldError as exc:
            raise DemoError(path, f"malformed sidecar: field {exc.field!r}: {exc.problem}") from exc
        # JSONDecodeError and UnicodeDecodeError are ValueErrors; nesting too deep for the
        # parser is a RecursionError.
        except (ValueError, RecursionError) as exc:
            raise DemoError(
                path, f"unreadable sidecar: not valid JSON ({type(exc).__name__}: {exc})"
            ) from exc

    def with_(self, **changes: Any) -> DemoMetadata:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)
