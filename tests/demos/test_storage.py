"""Demonstration storage: exact pixels through the codec, sidecar round trip, any frame source."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tissuerl.demos import DemoMetadata, Demonstration, DemoRecorder, record_source, sidecar_path
from tissuerl.vision import SimCameraSource, TrackerConfig, VideoFileSource
from tissuerl.vision.synthetic import corrupt, render_scene


def test_ffv1_round_trips_pixels_exactly(tmp_path):
    rng = np.random.default_rng(0)
    # Noise frames are the hardest case for a codec that would cheat (chroma subsampling).
    frames = [rng.integers(0, 256, (482, 644, 3), dtype=np.uint8) for _ in range(3)]
    frames.append(corrupt(render_scene(rng.uniform(100, 500, (4, 2)), [[200, 300]]), blur=3))
    with DemoRecorder(
        tmp_path / "exact.mkv", fps=2.0, control_period=0.5, classes=TrackerConfig().classes
    ) as rec:
        for f in frames:
            rec.write(f)
    back = list(rec.demonstration.frames())
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert np.array_equal(a, b)
    # The vision package's reader sees the same pixels.
    with VideoFileSource(rec.demonstration.path) as video:
        assert np.array_equal(video.read(), frames[0])


def test_a_lossy_codec_would_not_round_trip(tmp_path):
    # Why FFV1: MJPEG, the usual .avi choice, changes pixels (this test fails if it stops).
    frame = render_scene(np.array([[200.0, 200.0]]), np.array([[300.0, 300.0]]))
    w = cv2.VideoWriter(str(tmp_path / "x.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 2, (644, 482))
    w.write(frame)
    w.release()
    ok, back = cv2.VideoCapture(str(tmp_path / "x.avi")).read()
    assert ok and not np.array_equal(back, frame)


def test_sidecar_json_round_trip(tmp_path):
    meta = DemoMetadata(
        fps=10.0,
        control_period=0.5,
        width=644,
        height=482,
        num_frames=51,
        classes=TrackerConfig.for_counts(3, 1).classes,
        layout={"tissue": np.zeros((3, 2)), "robot": [[1.5, 2.5]]},
        targets=np.ones((3, 2)),
        source="camera",
        extra={"seed": 3},
    )
    assert meta.frames_per_period() == 5
    assert meta.duration_s == pytest.approx(5.1)
    path = meta.write(tmp_path / "x.mkv.json")
    back = DemoMetadata.read(path)
    assert back == meta
    assert back.class_named("tissue").num_points == 3
    assert back.tracker_config().classes == meta.classes
    with pytest.raises(ValueError, match="unknown class"):
        meta.with_(layout={"tool": [[0, 0]]})


def test_record_source_from_a_simulated_camera(tmp_path):
    rng = np.random.default_rng(1)
    tissue = np.array([[200.0, 150.0], [400.0, 150.0], [300.0, 200.0], [300.0, 350.0]])
    robot = np.array([[250.0, 280.0], [380.0, 280.0]])

    def render():
        return render_scene(tissue + rng.uniform(-2, 2, tissue.shape), robot)

    source = SimCameraSource(render, fps=4.0, max_frames=9)
    demo = record_source(
        source,
        tmp_path / "cam.mkv",
        control_period=0.5,
        classes=TrackerConfig().classes,
        layout={"tissue": tissue, "robot": robot},
        source_name="sim-camera",
    )
    assert isinstance(demo, Demonstration)
    assert demo.metadata.num_frames == 9 and demo.metadata.fps == 4.0
    assert demo.metadata.frames_per_period() == 2
    assert demo.metadata.source == "sim-camera"
    assert sidecar_path(demo.path).is_file()
    assert Demonstration(demo.path).metadata == demo.metadata
