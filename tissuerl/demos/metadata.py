"""The sidecar of a demonstration: what a learner needs beside the frames, as small JSON.

A demonstration is a video file (``demo.mkv``) and its sidecar (``demo.mkv.json``): frame rate,
control period, image size, marker colour classes and point counts, the first frame's marker
layout (which labels the tracks), the targets, where the frames came from and the tissuerl
version that wrote it; from format 2 on also the video's size in bytes and a checksum of
every frame's decoded pixels, which the loaders verify.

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

from tissuerl.vision.config import ColorClass, TrackerConfig

__all__ = [
    "CHECKSUM_ALGORITHM",
    "FORMAT_VERSION",
    "DemoError",
    "DemoMetadata",
    "SidecarFieldError",
    "UnverifiedDemoWarning",
    "check_sidecar",
    "frame_checksum",
    "sidecar_path",
]

# 1: no integrity data (still read, with an UnverifiedDemoWarning). 2: file_bytes, checksums.
FORMAT_VERSION = 2
CHECKSUM_ALGORITHM = "blake2b-128"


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


class SidecarFieldError(ValueError):
    """A sidecar's content breaks the schema (raised by :func:`check_sidecar`).

    Args:
        field: Where, as a path into the JSON (``"fps"``, ``"classes[1].num_points"``).
        problem: What is wrong with it.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"field {field!r}: {problem}")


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


# -- the schema -----------------------------------------------------------------------------
# Bounds far outside any real recording, there to turn a damaged number into an error
# instead of a huge allocation or a nonsense loop (a 10^8-frame video is 38 days at 30 fps).
_MAX_FPS = 10_000.0
_MAX_PERIOD_S = 3_600.0
_MAX_SIDE_PX = 16_384
_MAX_FRAMES = 100_000_000
_MAX_POINTS = 1_000
_MAX_COORD_PX = 1e6
_MAX_AREA_PX = 1e9
_MAX_FILE_BYTES = 1 << 50

_FIELDS_V1 = (
    "format_version",
    "fps",
    "control_period",
    "width",
    "height",
    "num_frames",
    "codec",
    "classes",
    "layout",
    "targets",
    "source",
    "tissuerl_version",
    "extra",
)
_FIELDS = {1: _FIELDS_V1, 2: (*_FIELDS_V1, "file_bytes", "checksums")}
_CLASS_FIELDS = ("name", "num_points", "hsv_ranges", "min_area_px", "max_area_px")
_CHECKSUM_FIELDS = ("algorithm", "frames")


def _show(value: Any) -> str:
    """The value as JSON would spell it (``null``, ``NaN``), cut short."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = f"<{type(value).__name__}>"  # not JSON, or an int too long to print
    return text if len(text) <= 40 else text[:37] + "..."


def _object(value: Any, field: str, keys: tuple[str, ...]) -> dict[str, Any]:
    """``value`` must be a JSON object with exactly ``keys``."""
    if not isinstance(value, dict):
        raise SidecarFieldError(field, f"expected a JSON object, got {_show(value)}")
    prefix = f"{field}." if field else ""
    for key in keys:
        if key not in value:
            raise SidecarFieldError(prefix + key, "missing")
    for key in value:
        if key not in keys:
            raise SidecarFieldError(
                prefix + str(key), f"unknown field (expected only {', '.join(keys)})"
            )
    return value


def _int(value: Any, field: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SidecarFieldError(field, f"expected a whole number, got {_show(value)}")
    if not lo <= value <= hi:
        raise SidecarFieldError(field, f"must be in {lo}..{hi}, got {_show(value)}")
    return value


def _real(value: Any, field: str, lo: float, hi: float, *, above: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` if ``above``); ints are taken too."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SidecarFieldError(field, f"expected a number, got {_show(value)}")
    # Compared before float(): a huge JSON integer must not overflow, and NaN fails both.
    ok = (lo < value if above else lo <= value) and value <= hi
    if not ok:
        bounds = f"{'(' if above else '['}{lo:g}, {hi:g}]"
        raise SidecarFieldError(field, f"must be a finite number in {bounds}, got {_show(value)}")
    return float(value)


def _text(value: Any, field: str, max_len: int = 200) -> str:
    if not isinstance(value, str) or len(value) > max_len:
        raise SidecarFieldError(field, f"expected text of at most {max_len} characters")
    return value


def _list(value: Any, field: str, *, length: int | None = None, max_len: int) -> list[Any]:
    if not isinstance(value, list):
        raise SidecarFieldError(field, f"expected a JSON list, got {_show(value)}")
    if length is not None and len(value) != length:
        raise SidecarFieldError(field, f"expected {length} entries, got {len(value)}")
    if not 1 <= len(value) <= max_len:
        raise SidecarFieldError(field, f"expected 1 to {max_len} entries, got {len(value)}")
    return value


def _pixel_list(value: Any, field: str, num: int | None = None) -> tuple[tuple[float, float], ...]:
    """A list of ``[u, v]`` pixel positions (``num`` of them, if given)."""
    pts = _list(value, field, length=num, max_len=_MAX_POINTS)
    return tuple(
        tuple(
            _real(x, f"{field}[{i}][{j}]", -_MAX_COORD_PX, _MAX_COORD_PX)
            for j, x in enumerate(_list(p, f"{field}[{i}]", length=2, max_len=2))
        )
        for i, p in enumerate(pts)
    )


def _color_class(value: Any, field: str) -> ColorClass:
    c = _object(value, field, _CLASS_FIELDS)
    ranges = tuple(
        tuple(
            tuple(
                _int(x, f"{field}.hsv_ranges[{i}][{j}][{k}]", 0, 255)
                for k, x in enumerate(
                    _list(bound, f"{field}.hsv_ranges[{i}][{j}]", length=3, max_len=3)
                )
            )
            for j, bound in enumerate(_list(box, f"{field}.hsv_ranges[{i}]", length=2, max_len=2))
        )
        for i, box in enumerate(_list(c["hsv_ranges"], f"{field}.hsv_ranges", max_len=16))
    )
    args = dict(
        name=_text(c["name"], f"{field}.name", 64),
        num_points=_int(c["num_points"], f"{field}.num_points", 1, _MAX_POINTS),
        hsv_ranges=ranges,
        min_area_px=_real(c["min_area_px"], f"{field}.min_area_px", 0.0, _MAX_AREA_PX),
        max_area_px=_real(c["max_area_px"], f"{field}.max_area_px", 0.0, _MAX_AREA_PX),
    )
    try:
        return ColorClass(**args)
    except ValueError as exc:  # ColorClass's own checks: identifier name, hue < 180, lo <= hi
        raise SidecarFieldError(field, str(exc)) from exc


def _checksums(value: Any, num_frames: int) -> tuple[str, ...]:
    c = _object(value, "checksums", _CHECKSUM_FIELDS)
    if c["algorithm"] != CHECKSUM_ALGORITHM:
        raise SidecarFieldError(
            "checksums.algorithm",
            f"this tissuerl verifies {CHECKSUM_ALGORITHM!r}, got {_show(c['algorithm'])}",
        )
    frames = c["frames"]
    if not isinstance(frames, list) or len(frames) != num_frames:
        got = f"{len(frames)} entries" if isinstance(frames, list) else _show(frames)
        raise SidecarFieldError(
            "checksums.frames", f"expected one checksum per frame ({num_frames}), got {got}"
        )
    for i, digest in enumerate(frames):
        if not (isinstance(digest, str) and len(digest) == 32 and _is_hex(digest)):
            raise SidecarFieldError(
                f"checksums.frames[{i}]", f"expected 32 lowercase hex digits, got {_show(digest)}"
            )
    return tuple(frames)


def _is_hex(text: str) -> bool:
    return all(ch in "0123456789abcdef" for ch in text)


def _extra(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SidecarFieldError("extra", f"expected a JSON object, got {_show(value)}")
    try:
        json.dumps(value, allow_nan=False)
    except ValueError as exc:
        raise SidecarFieldError("extra", "holds NaN or an infinite number") from exc
    if "topic" in value and not (isinstance(value["topic"], str) and value["topic"]):
        raise SidecarFieldError("extra.topic", "expected the image topic's name")
    return value


def check_sidecar(d: Any) -> dict[str, Any]:
    """Checks a parsed sidecar against the schema; returns :class:`DemoMetadata`'s arguments.

    Every field is required (``targets`` may be null); format 2 adds ``file_bytes`` and
    ``checksums``; nothing else is allowed at the top level or in a colour class.

    Args:
        d: The sidecar's parsed JSON (any value).

    Returns:
        Keyword arguments of :class:`DemoMetadata`, converted and checked.

    Raises:
        SidecarFieldError: naming the first field at fault and what is wrong with it.
    """
    if not isinstance(d, dict):
        raise SidecarFieldError("(top level)", f"expected a JSON object, got {_show(d)}")
    if "format_version" not in d:
        raise SidecarFieldError("format_version", "missing")
    version = _int(d["format_version"], "format_version", 1, 1 << 31)
    if version > FORMAT_VERSION:
        raise SidecarFieldError(
            "format_version",
            f"{version} is newer than this tissuerl reads ({FORMAT_VERSION}); upgrade tissuerl",
        )
    _object(d, "", _FIELDS[version])
    classes = tuple(
        _color_class(c, f"classes[{i}]")
        for i, c in enumerate(_list(d["classes"], "classes", max_len=64))
    )
    counts = {c.name: c.num_points for c in classes}
    if len(counts) != len(classes):
        raise SidecarFieldError("classes", "two colour classes have the same name")
    layout = d["layout"]
    if not isinstance(layout, dict):
        raise SidecarFieldError("layout", f"expected a JSON object, got {_show(layout)}")
    for name in layout:
        if name not in counts:
            raise SidecarFieldError(f"layout.{name}", f"no colour class {name!r} in classes")
    num_frames = _int(d["num_frames"], "num_frames", 0, _MAX_FRAMES)
    args = dict(
        fps=_real(d["fps"], "fps", 0.0, _MAX_FPS, above=True),
        control_period=_real(d["control_period"], "control_period", 0.0, _MAX_PERIOD_S, above=True),
        width=_int(d["width"], "width", 1, _MAX_SIDE_PX),
        height=_int(d["height"], "height", 1, _MAX_SIDE_PX),
        num_frames=num_frames,
        classes=classes,
        layout={n: _pixel_list(p, f"layout.{n}", counts[n]) for n, p in layout.items()},
        targets=None if d["targets"] is None else _pixel_list(d["targets"], "targets"),
        source=_text(d["source"], "source"),
        tissuerl_version=_text(d["tissuerl_version"], "tissuerl_version", 64),
        codec=_text(d["codec"], "codec", 16),
        extra=_extra(d["extra"]),
    )
    if version >= 2:
        args["file_bytes"] = _int(d["file_bytes"], "file_bytes", 1, _MAX_FILE_BYTES)
        args["frame_checksums"] = _checksums(d["checksums"], num_frames)
    return args


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise SidecarFieldError(key, "appears twice in one JSON object")
        out[key] = value
    return out


@dataclasses.dataclass(frozen=True)
class DemoMetadata:
    """Everything about a demonstration except its frames.

    Args:
        fps: Frame rate of the video, frames per second of (simulated or real) time.
        control_period: Seconds between robot commands; loading samples a frame every
            ``fps * control_period`` frames.
        width: Frame width, pixels.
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
            one with data appended fails before decoding. None for format 1 sidecars.
        frame_checksums: Per frame, :func:`frame_checksum` of its decoded RGB pixels (given
            with ``file_bytes``). None: a sidecar of format 1, written before tissuerl
            recorded checksums; its frames load unverified, with an
            :class:`UnverifiedDemoWarning`.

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

    @property
    def verifiable(self) -> bool:
        """Whether the sidecar holds the file size and per-frame checksums (format 2)."""
        return self.frame_checksums is not None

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
        """A JSON-able dictionary (the sidecar's content): format 2, or 1 without checksums."""
        d = {
            "format_version": FORMAT_VERSION if self.verifiable else 1,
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
        if self.verifiable:
            d["file_bytes"] = self.file_bytes
            d["checksums"] = {"algorithm": CHECKSUM_ALGORITHM, "frames": list(self.frame_checksums)}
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
        return cls.from_dict(json.loads(text, object_pairs_hook=_no_duplicate_keys))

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
