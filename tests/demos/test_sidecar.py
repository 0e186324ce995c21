"""The sidecar schema: every malformed sidecar is a DemoError naming the file and the field."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tissuerl.demos import DemoError, DemoMetadata
from tissuerl.demos.metadata import FORMAT_VERSION, check_sidecar, frame_checksum
from tissuerl.vision import TrackerConfig


def _meta(**changes) -> DemoMetadata:
    meta = DemoMetadata(
        fps=4.0,
        control_period=0.5,
        width=64,
        height=48,
        num_frames=3,
        classes=TrackerConfig().classes,
        layout={"robot": [[1.0, 2.0], [3.0, 4.0]]},
        targets=np.ones((4, 2)),
        source="test",
        file_bytes=1234,
        frame_checksums=[frame_checksum(np.full((48, 64, 3), i, np.uint8)) for i in range(3)],
    )
    return meta.with_(**changes)


def _read(tmp_path, content: str | bytes):
    path = tmp_path / "demo.mkv.json"
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return DemoMetadata.read(path)


def test_round_trip_and_format_versions(tmp_path):
    meta = _meta()
    assert DemoMetadata.read(meta.write(tmp_path / "a.mkv.json")) == meta
    assert meta.to_dict()["format_version"] == FORMAT_VERSION == 2
    # Without checksums it is the format written before them, which still reads.
    legacy = meta.with_(file_bytes=None, frame_checksums=None)
    d = legacy.to_dict()
    assert d["format_version"] == 1 and "checksums" not in d and "file_bytes" not in d
    assert DemoMetadata.from_dict(d) == legacy and not legacy.verifiable


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        ("[1, 2, 3]", "(top level)", "expected a JSON object, got [1, 2, 3]"),
        ("null", "(top level)", "got null"),
        ("3.5", "(top level)", "got 3.5"),
        ('"demo"', "(top level)", 'got "demo"'),
        ("{}", "format_version", "missing"),
        ('{"format_version": 5}', "format_version", "newer than this tissuerl reads"),
    ],
)
def test_not_a_sidecar_object(tmp_path, text, field, problem):
    with pytest.raises(DemoError, match="malformed sidecar") as err:
        _read(tmp_path, text)
    assert err.value.path.name == "demo.mkv.json"
    assert f"field '{field}': " in str(err.value) and problem in str(err.value)


@pytest.mark.parametrize(
    ("edit", "field", "problem"),
    [
        (lambda d: d.update(fps=float("nan")), "fps", "got NaN"),
        (lambda d: d.update(fps=float("inf")), "fps", "finite number in (0, 10000]"),
        (lambda d: d.update(control_period=-0.5), "control_period", "got -0.5"),
        (lambda d: d.update(width=10**40), "width", "must be in 1..16384"),
        (lambda d: d.update(height=48.0), "height", "expected a whole number"),
        (lambda d: d.update(num_frames=True), "num_frames", "expected a whole number, got true"),
        (lambda d: d.pop("codec"), "codec", "missing"),
        (lambda d: d.update(colour="green"), "colour", "unknown field"),
        (lambda d: d["classes"][0].update(num_points=-1), "classes[0].num_points", "1..1000"),
        (lambda d: d["classes"][1].pop("max_area_px"), "classes[1].max_area_px", "missing"),
        (
            lambda d: d["classes"][0]["hsv_ranges"][0][1].append(3),
            "classes[0].hsv_ranges[0][1]",
            "3 entries",
        ),
        (lambda d: d["classes"][0].update(name="not a name"), "classes[0]", "identifier"),
        (lambda d: d["layout"].update(tool=[[0, 0]]), "layout.tool", "no colour class 'tool'"),
        (lambda d: d["layout"]["robot"].pop(), "layout.robot", "expected 2 entries, got 1"),
        (lambda d: d["targets"][2].__setitem__(0, "7"), "targets[2][0]", "expected a number"),
        (lambda d: d.update(extra={"x": float("nan")}), "extra", "NaN"),
        (lambda d: d.update(extra={"topic": 5}), "extra.topic", "image topic"),
        (lambda d: d.update(file_bytes=0), "file_bytes", "must be in 1.."),
        (lambda d: d["checksums"].update(algorithm="md5"), "checksums.algorithm", "blake2b-128"),
        (lambda d: d["checksums"]["frames"].pop(), "checksums.frames", "one checksum per frame"),
        (lambda d: d["checksums"]["frames"].__setitem__(1, "ABC"), "checksums.frames[1]", "hex"),
        (lambda d: d.update(format_version=1), "file_bytes", "unknown field"),
    ],
)
def test_malformed_fields_are_named(tmp_path, edit, field, problem):
    d = _meta().to_dict()
    edit(d)
    with pytest.raises(DemoError, match="malformed sidecar") as err:
        _read(tmp_path, json.dumps(d))
    assert f"field '{field}': " in str(err.value) and problem in str(err.value), str(err.value)


@pytest.mark.parametrize(
    "content",
    [
        b'{"fps": ',  # cut short
        b"\xff\xfe\x00garbage",  # not text
        b"[" * 100_000 + b"]" * 100_000,  # deeper than the parser goes
        b"{" + b"1" * 5000 + b"}",  # an integer longer than Python parses
    ],
)
def test_text_that_is_not_json(tmp_path, content):
    with pytest.raises(DemoError, match="unreadable sidecar: not valid JSON") as err:
        _read(tmp_path, content)
    assert err.value.path.name == "demo.mkv.json"


def test_duplicate_keys_are_an_error(tmp_path):
    text = _meta().to_json()
    text = text.replace('"fps": 4.0', '"fps": 4.0, "fps": 8.0')
    with pytest.raises(DemoError, match="field 'fps': appears twice"):
        _read(tmp_path, text)


def test_check_sidecar_returns_the_arguments():
    args = check_sidecar(_meta().to_dict())
    assert args["num_frames"] == 3 and len(args["frame_checksums"]) == 3
    assert DemoMetadata(**args) == _meta()
