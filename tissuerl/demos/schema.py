"""The sidecar's schema: every field of a demonstration's JSON sidecar, checked in one place.

:func:`check_sidecar` turns any parsed JSON value into :class:`~tissuerl.demos.DemoMetadata`'s
arguments or raises :class:`SidecarFieldError` naming the first field at fault: a value that
is not the expected object, a missing or unknown field, a wrong type (a boolean is no
number), NaN, a negative or an absurdly large number. A stereo demonstration's sidecar
(format 3) adds a ``"stereo"`` object (:class:`~tissuerl.demos.views.StereoInfo`), checked
here too, its calibration included; format 4 adds the two-file layout, whose
``stereo.views`` name each view's file with its size and checksums (the top level's
``file_bytes`` and ``checksums`` are null then).
"""

from __future__ import annotations

import json
from typing import Any

from tissuerl.demos.views import LAYOUTS, VIEWS, StereoInfo, ViewFile
from tissuerl.vision.calibration import CalibrationError, StereoCalibration
from tissuerl.vision.config import ColorClass

__all__ = [
    "CHECKSUM_ALGORITHM",
    "FORMAT_VERSION",
    "STEREO_FORMAT_VERSION",
    "TWO_FILES_FORMAT_VERSION",
    "SidecarFieldError",
    "check_sidecar",
    "no_duplicate_keys",
]

# 1: no integrity data (still read, with an UnverifiedDemoWarning). 2: file_bytes, checksums
# (what single-view recordings write). 3: format 2 plus "stereo" (stereo recordings, both
# views side by side). 4: format 3 plus the "two_files" layout (stereo.views; a tissuerl that
# reads only 3 then says to upgrade instead of failing on an unknown field).
FORMAT_VERSION = 2
STEREO_FORMAT_VERSION = 3
TWO_FILES_FORMAT_VERSION = 4
_NEWEST = TWO_FILES_FORMAT_VERSION
CHECKSUM_ALGORITHM = "blake2b-128"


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
_MAX_COORD_MM = 1e6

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
_FIELDS[3] = (*_FIELDS[2], "stereo")
_FIELDS[4] = _FIELDS[3]
_STEREO_FIELDS = (
    "layout",
    "view_width",
    "view_height",
    "calibration",
    "calibration_file",
    "calibration_checksum",
    "frame",
    "unit",
    "task",
    "layout_mm",
    "targets_mm",
)
_VIEW_FIELDS = ("file", "file_bytes", "checksums")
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


def _checksums(value: Any, num_frames: int, field: str = "checksums") -> tuple[str, ...]:
    c = _object(value, field, _CHECKSUM_FIELDS)
    if c["algorithm"] != CHECKSUM_ALGORITHM:
        raise SidecarFieldError(
            f"{field}.algorithm",
            f"this tissuerl verifies {CHECKSUM_ALGORITHM!r}, got {_show(c['algorithm'])}",
        )
    frames = c["frames"]
    if not isinstance(frames, list) or len(frames) != num_frames:
        got = f"{len(frames)} entries" if isinstance(frames, list) else _show(frames)
        raise SidecarFieldError(
            f"{field}.frames", f"expected one checksum per frame ({num_frames}), got {got}"
        )
    for i, digest in enumerate(frames):
        if not (isinstance(digest, str) and len(digest) == 32 and _is_hex(digest)):
            raise SidecarFieldError(
                f"{field}.frames[{i}]", f"expected 32 lowercase hex digits, got {_show(digest)}"
            )
    return tuple(frames)


def _views(value: Any, num_frames: int) -> dict[str, ViewFile]:
    """``stereo.views``: per view its file, size and per-frame checksums (all frames each)."""
    v = _object(value, "stereo.views", VIEWS)
    out = {}
    for name in VIEWS:
        field = f"stereo.views.{name}"
        e = _object(v[name], field, _VIEW_FIELDS)
        if not _text(e["file"], f"{field}.file", 1000):
            raise SidecarFieldError(f"{field}.file", "empty: expected the view's video file")
        out[name] = ViewFile(
            file=e["file"],
            file_bytes=_int(e["file_bytes"], f"{field}.file_bytes", 1, _MAX_FILE_BYTES),
            frame_checksums=_checksums(e["checksums"], num_frames, f"{field}.checksums"),
        )
    if out["left"].file == out["right"].file:
        raise SidecarFieldError(
            "stereo.views.right.file", f"the left view's file too ({_show(out['left'].file)})"
        )
    return out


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


def _mm_list(value: Any, field: str, num: int | None = None) -> tuple[tuple[float, ...], ...]:
    """A list of ``[x, y, z]`` positions in mm (``num`` of them, if given)."""
    pts = _list(value, field, length=num, max_len=_MAX_POINTS)
    return tuple(
        tuple(
            _real(x, f"{field}[{i}][{j}]", -_MAX_COORD_MM, _MAX_COORD_MM)
            for j, x in enumerate(_list(p, f"{field}[{i}]", length=3, max_len=3))
        )
        for i, p in enumerate(pts)
    )


def _stereo(
    value: Any, width: int, height: int, counts: dict[str, int], num_frames: int, version: int
) -> StereoInfo:
    if not isinstance(value, dict):
        raise SidecarFieldError("stereo", f"expected a JSON object, got {_show(value)}")
    if "layout" not in value:
        raise SidecarFieldError("stereo.layout", "missing")
    if value["layout"] not in LAYOUTS:
        raise SidecarFieldError(
            "stereo.layout", f"this tissuerl reads {list(LAYOUTS)}, got {_show(value['layout'])}"
        )
    two_files = value["layout"] == "two_files"
    if two_files and version < TWO_FILES_FORMAT_VERSION:
        raise SidecarFieldError(
            "stereo.layout",
            f"'two_files' is a format {TWO_FILES_FORMAT_VERSION} layout, but format_version "
            f"is {version}",
        )
    s = _object(value, "stereo", (*_STEREO_FIELDS, "views") if two_files else _STEREO_FIELDS)
    vw = _int(s["view_width"], "stereo.view_width", 1, _MAX_SIDE_PX)
    vh = _int(s["view_height"], "stereo.view_height", 1, _MAX_SIDE_PX)
    if (width, height) != (2 * vw, vh):
        raise SidecarFieldError(
            "stereo.view_width",
            f"two {vw}x{vh} views side by side make a {2 * vw}x{vh} frame, but the sidecar's "
            f"frames are {width}x{height}",
        )
    cal = None
    if s["calibration"] is not None:
        try:
            cal = StereoCalibration.from_dict(s["calibration"])
        except (CalibrationError, TypeError, ValueError) as exc:
            raise SidecarFieldError(
                "stereo.calibration", f"not a stereo calibration: {exc}"
            ) from exc
        if tuple(cal.image_size) != (vw, vh):
            raise SidecarFieldError(
                "stereo.calibration",
                f"calibrated for {cal.image_size[0]}x{cal.image_size[1]} images, but the "
                f"views are {vw}x{vh}",
            )
    file = (
        None
        if s["calibration_file"] is None
        else _text(s["calibration_file"], "stereo.calibration_file", 1000)
    )
    if cal is None and file is None:
        raise SidecarFieldError(
            "stereo.calibration",
            "null, and so is calibration_file: the demonstration names no "
            "calibration (embed StereoCalibration.to_dict() or name a saved calibration file)",
        )
    digest = s["calibration_checksum"]
    if not (isinstance(digest, str) and len(digest) == 32 and _is_hex(digest)):
        raise SidecarFieldError(
            "stereo.calibration_checksum", f"expected 32 lowercase hex digits, got {_show(digest)}"
        )
    for key, want in (("frame", "camera"), ("unit", "mm")):
        if s[key] != want:
            raise SidecarFieldError(f"stereo.{key}", f"expected {want!r}, got {_show(s[key])}")
    task = None if s["task"] is None else _text(s["task"], "stereo.task", 64)
    layout = s["layout_mm"]
    if not isinstance(layout, dict):
        raise SidecarFieldError("stereo.layout_mm", f"expected a JSON object, got {_show(layout)}")
    for name in layout:
        if name not in counts:
            raise SidecarFieldError(f"stereo.layout_mm.{name}", f"no colour class {name!r}")
    # Parsed before StereoInfo's own checks, so that their errors keep their fields.
    parts = dict(
        views=_views(s["views"], num_frames) if two_files else None,
        layout_mm={n: _mm_list(p, f"stereo.layout_mm.{n}", counts[n]) for n, p in layout.items()},
        targets_mm=None
        if s["targets_mm"] is None
        else _mm_list(s["targets_mm"], "stereo.targets_mm"),
    )
    try:
        return StereoInfo(
            view_width=vw,
            view_height=vh,
            calibration=cal,
            calibration_file=file,
            calibration_checksum=digest,
            layout=s["layout"],
            task=task,
            **parts,
        )
    except ValueError as exc:  # the checksum of the embedded calibration
        raise SidecarFieldError("stereo.calibration", str(exc)) from exc


def check_sidecar(d: Any) -> dict[str, Any]:
    """Checks a parsed sidecar against the schema; returns :class:`DemoMetadata`'s arguments.

    Every field is required (``targets`` may be null); format 2 adds ``file_bytes`` and
    ``checksums``, format 3 (stereo) ``stereo``, format 4 the two-file layout (``stereo.views``
    required, the top level's ``file_bytes`` and ``checksums`` null); nothing else is allowed
    at the top level, in a colour class or in ``stereo``.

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
    if version > _NEWEST:
        raise SidecarFieldError(
            "format_version",
            f"{version} is newer than this tissuerl reads ({_NEWEST}); upgrade tissuerl",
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
    if version >= 3:
        args["stereo"] = _stereo(
            d["stereo"], args["width"], args["height"], counts, num_frames, version
        )
    if version >= 3 and args["stereo"].layout == "two_files":
        for key in ("file_bytes", "checksums"):
            if d[key] is not None:
                raise SidecarFieldError(
                    key,
                    "must be null in a two-file stereo demonstration (each view's file has its "
                    "own, in stereo.views)",
                )
    elif version >= 2:
        args["file_bytes"] = _int(d["file_bytes"], "file_bytes", 1, _MAX_FILE_BYTES)
        args["frame_checksums"] = _checksums(d["checksums"], num_frames)
    return args


def no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads``'s ``object_pairs_hook`` that refuses a key given twice in one object."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise SidecarFieldError(key, "appears twice in one JSON object")
        out[key] = value
    return out
