"""Frame sources and overlays."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tissuerl.vision import (
    CameraDeviceSource,
    FrameSource,
    FrameSourceError,
    MarkerTracker,
    SimCameraSource,
    VideoFileSource,
    VideoWriter,
    draw_overlay,
    write_png,
    write_video,
)
from tissuerl.vision.overlay import GREEN, WHITE, YELLOW
from tissuerl.vision.synthetic import render_scene

TISSUE = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
ROBOT = np.array([[200.0, 120.0], [440.0, 120.0]])


@pytest.mark.parametrize("suffix", [".avi", ".mp4"])
def test_video_round_trip_keeps_rgb_order_and_markers(tmp_path, suffix):
    frames = [render_scene(TISSUE + k, ROBOT) for k in range(5)]
    path = write_video(tmp_path / f"clip{suffix}", frames, fps=10)
    tracker = MarkerTracker()
    tracker.reset(expected={"tissue": TISSUE, "robot": ROBOT})
    with VideoFileSource(path) as video:
        assert isinstance(video, FrameSource)
        assert video.size == (644, 482) and video.fps == pytest.approx(10)
        read = list(video)
    assert len(read) == 5
    # RGB survives BGR files: the green disc is still green, not red or blue.
    u, v = TISSUE[0].astype(int)
    r, g, b = read[0][v, u].astype(int)
    assert g > 200 and r < 60 and b < 60
    for k, frame in enumerate(read):
        res = tracker.track(frame)
        assert res.tracking_ok
        np.testing.assert_allclose(res.positions["tissue"], TISSUE + k, atol=0.6)  # lossy codec


def test_missing_files_and_devices_raise_frame_source_error(tmp_path):
    with pytest.raises(FrameSourceError, match="no video file"):
        VideoFileSource(tmp_path / "missing.mp4")
    with pytest.raises(FrameSourceError, match="camera device 97"):
        CameraDeviceSource(97)


def test_sim_camera_source_reads_a_render_callable_and_paces_itself():
    calls = []

    def render():
        calls.append(1)
        return render_scene(TISSUE + len(calls), ROBOT)

    with SimCameraSource(render, fps=50.0, realtime=True, max_frames=4) as cam:
        assert cam.size == (644, 482)
        import time

        t0 = time.monotonic()
        frames = list(cam)
        elapsed = time.monotonic() - t0
    assert len(frames) == 4 and len(calls) == 4
    assert elapsed >= 3 / 50.0 * 0.9
    assert not np.array_equal(frames[0], frames[1])


def test_sim_camera_source_rejects_what_cannot_render():
    with pytest.raises(TypeError, match="render"):
        SimCameraSource(object())


def test_overlay_draws_markers_targets_and_scaled_arrows():
    frame = render_scene(TISSUE, ROBOT, lattice=False)
    before = frame.copy()
    out = draw_overlay(
        frame,
        tissue_px=TISSUE,
        robot_px=ROBOT,
        target_px=TISSUE + [0.0, 40.0],
        robot_motion=np.array([[0.0, 5.0], [0.0, 0.0]]),
        tissue_motion=np.zeros((4, 2)),
        scale=10.0,
        text="error 120 px^2",
    )
    assert np.array_equal(frame, before)  # the input is left alone
    assert out.shape == frame.shape and out.dtype == np.uint8
    # Yellow ring around wrist 0, white cross at target 0, green ring around tissue point 0.
    assert tuple(out[120, 200 + 12]) == pytest.approx(YELLOW, abs=60)
    assert tuple(out[240, 260]) == pytest.approx(WHITE, abs=30)
    assert tuple(out[200, 260 - 10]) == pytest.approx(GREEN, abs=60)
    # The commanded 5 px move is drawn 10 times longer: the arrow reaches v ~ 170.
    col = out[130:175, 200].astype(int)
    yellow_rows = np.flatnonzero((col[:, 0] > 200) & (col[:, 1] > 180) & (col[:, 2] < 80))
    assert yellow_rows.max() + 130 >= 165


def test_overlay_marks_points_not_found_in_red():
    frame = render_scene(TISSUE, ROBOT, lattice=False)
    out = draw_overlay(frame, tissue_px=TISSUE, tissue_found=[True, False, True, True])
    r, g, b = out[200, 380 - 10].astype(int)
    assert r > 200 and g < 90


def test_png_and_video_writer(tmp_path):
    frame = render_scene(TISSUE, ROBOT)
    path = write_png(tmp_path / "sub" / "frame.png", frame)
    back = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, frame)
    with VideoWriter(tmp_path / "v.mp4", fps=2) as video:
        video.write(frame)
        with pytest.raises(ValueError, match="frame size"):
            video.write(frame[:100])
    assert video.frames_written == 1 and (tmp_path / "v.mp4").stat().st_size > 0
    with pytest.raises(ValueError, match=".mp4 or .avi"):
        VideoWriter(tmp_path / "v.gif")
