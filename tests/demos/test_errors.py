"""Broken demonstrations give a clear DemoError naming the file and the problem."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.demos import DemoError, DemoRecorder, load_demonstrations, sidecar_path
from tissuerl.demos.metadata import UnverifiedDemoWarning
from tissuerl.vision import TrackerConfig


def _load(path, **kwargs):
    return load_demonstrations(path, progress=False, verbose=False, **kwargs)


def _edit_sidecar(path, **changes):
    side = sidecar_path(path)
    d = json.loads(side.read_text())
    d.update(changes)
    side.write_text(json.dumps(d))


def _make_legacy(path):
    """Turns a sidecar into one written before checksums (format 1)."""
    side = sidecar_path(path)
    d = json.loads(side.read_text())
    del d["file_bytes"], d["checksums"]
    d["format_version"] = 1
    side.write_text(json.dumps(d))


def test_missing_file(tmp_path):
    with pytest.raises(DemoError, match="no such file") as err:
        _load(tmp_path / "nope.mkv")
    assert err.value.path.name == "nope.mkv"


def test_missing_sidecar(demo_copy):
    sidecar_path(demo_copy).unlink()
    with pytest.raises(DemoError, match="no sidecar") as err:
        _load(demo_copy)
    assert "demo.mkv" in str(err.value)


def test_unreadable_video(demo_copy):
    demo_copy.write_bytes(b"this is not a video" * 100)
    with pytest.raises(DemoError, match="unreadable video") as err:
        _load(demo_copy)
    assert str(demo_copy) in str(err.value)


@pytest.mark.parametrize("legacy", [False, True])
def test_truncated_video(demo_copy, legacy):
    # With checksums the file size gives it away before decoding; without, the frame count.
    if legacy:
        _make_legacy(demo_copy)
    data = demo_copy.read_bytes()
    demo_copy.write_bytes(data[: len(data) // 2])
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    with (
        pytest.warns(UnverifiedDemoWarning) if legacy else contextlib.nullcontext(),
        pytest.raises(DemoError, match="decoded 12 of" if legacy else "truncated") as err,
    ):
        _load(demo_copy, buffer=buffer)
    assert str(demo_copy) in str(err.value)
    assert len(buffer) == 0


def test_video_shorter_than_two_control_periods(tmp_path):
    path = tmp_path / "short.mkv"
    frame = np.full((48, 64, 3), 50, np.uint8)
    with DemoRecorder(path, fps=2.0, control_period=0.5, classes=TrackerConfig().classes) as rec:
        rec.write(frame)
        rec.write(frame)
    with pytest.raises(DemoError, match="too short") as err:
        _load(path)
    assert "short.mkv" in str(err.value) and "two control periods" in str(err.value)


@pytest.mark.parametrize(
    ("changes", "match", "legacy"),
    [
        ({"width": 640}, "the video is 644x482 but its sidecar says 640x482", False),
        ({"height": 480}, "sidecar says 644x480", False),
        ({"fps": 30.0}, "runs at 4 fps but its sidecar says 30 fps", False),
        (
            {"num_frames": 100},
            "'checksums.frames': expected one checksum per frame \\(100\\)",
            False,
        ),
        # Without checksums to count, the decoded frames are counted against num_frames.
        ({"num_frames": 100}, "decoded 25 of the sidecar's 100 frames", True),
        ({"num_frames": 10}, "more frames than the sidecar's 10", True),
        ({"fps": "fast"}, "malformed sidecar: field 'fps': expected a number", False),
    ],
)
def test_sidecar_that_disagrees_with_the_video(demo_copy, changes, match, legacy):
    if legacy:
        _make_legacy(demo_copy)
    _edit_sidecar(demo_copy, **changes)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    with (
        pytest.warns(UnverifiedDemoWarning) if legacy else contextlib.nullcontext(),
        pytest.raises(DemoError, match=match) as err,
    ):
        _load(demo_copy, buffer=buffer)
    assert "demo.mkv" in str(err.value)
    assert len(buffer) == 0


def test_recorder_leaves_nothing_when_recording_fails(tmp_path):
    path = tmp_path / "failed.mkv"
    frame = np.full((48, 64, 3), 50, np.uint8)
    rec = DemoRecorder(path, fps=2.0, control_period=0.5, classes=TrackerConfig().classes)
    with pytest.raises(RuntimeError, match="operator fell asleep"), rec:
        rec.write(frame)
        assert list(tmp_path.glob("*.mkv")) == []  # nothing a glob could take for a demo
        raise RuntimeError("operator fell asleep")
    assert list(tmp_path.iterdir()) == []


def test_recorder_rejects_a_control_period_that_is_not_whole_frames(tmp_path):
    with pytest.raises(ValueError, match="whole number of frames"):
        DemoRecorder(
            tmp_path / "x.mkv", fps=3.0, control_period=0.5, classes=TrackerConfig().classes
        )
    assert list(tmp_path.iterdir()) == []
