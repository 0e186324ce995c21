"""Stereo demonstrations of the 3-D task: recorded side by side in one FFV1 file, loaded in mm.

One scripted demonstration (20 actions of the Jacobian servo on ``tissue3d``, real MuJoCo
renders) is recorded per module; tests damage copies of it.
"""

from __future__ import annotations

import dataclasses
import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from tissuerl.demos import (
    DemoError,
    DemoMetadata,
    Demonstration,
    DemoRecorder,
    StereoInfo,
    frame_checksum,
    join_views,
    load_demonstrations,
    record_stereo_demos,
    sidecar_path,
    split_views,
)
from tissuerl.demos.metadata import STEREO_FORMAT_VERSION, check_sidecar
from tissuerl.demos.stereo import CALIBRATION_FILE

from .conftest import edit_sidecar, load_stereo, record_synthetic

ACTIONS = 20


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("stereo")
    (rec,) = record_stereo_demos("tissue3d", seeds=[0], out_dir=out, max_actions=ACTIONS)
    return rec


@pytest.fixture
def copy(recording, tmp_path):
    """A copy of the recorded demonstration (video, sidecar, calibration file)."""
    src = recording.demonstration.path
    dst = tmp_path / src.name
    for a, b in ((src, dst), (sidecar_path(src), sidecar_path(dst))):
        shutil.copy(a, b)
    shutil.copy(src.parent / CALIBRATION_FILE, tmp_path / CALIBRATION_FILE)
    return dst


def test_a_recording_decodes_bit_exactly_and_its_sidecar_validates(recording):
    import tissuerl

    demo = recording.demonstration
    m = demo.metadata
    assert recording.truth.shape[0] == ACTIONS and m.num_frames == ACTIONS + 1
    raw = json.loads(sidecar_path(demo.path).read_text())
    assert raw["format_version"] == STEREO_FORMAT_VERSION
    assert DemoMetadata(**check_sidecar(raw)) == m == DemoMetadata.read(sidecar_path(demo.path))
    s = m.stereo
    assert (s.layout, s.frame, s.unit, s.task) == ("side_by_side", "camera", "mm", "tissue3d")
    assert (m.width, m.height) == (2 * s.view_width, s.view_height) == (1288, 482)
    assert m.fps * m.control_period == 1 and m.extra["frames_per_period"] == 1
    assert [c.name for c in m.classes] == ["tissue", "robot"]
    env = tissuerl.make("tissue3d", seed=0, from_pixels=True)
    try:
        first = env.reset()
        assert s.calibration == env.stereo_calibration()
        assert s.resolve_calibration(sidecar_path(demo.path)) == env.stereo_calibration()
        np.testing.assert_array_equal(s.layout_mm["tissue"], first["tissue_mm"].numpy())
        rendered = join_views(first["pixels"].numpy(), first["pixels_right"].numpy())
    finally:
        env.close()
    # Decoded by OpenCV directly, not through the reader that checks checksums.
    cap = cv2.VideoCapture(str(demo.path), cv2.CAP_FFMPEG)
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    assert [frame_checksum(f) for f in frames] == list(m.frame_checksums)
    np.testing.assert_array_equal(frames[0], rendered)  # the env's own pixels, exactly
    left, right = split_views(frames[0], s.view_width)
    assert left.shape == right.shape == (482, 644, 3) and not np.array_equal(left, right)


def test_loaded_transitions_match_the_simulator(recording):
    from tissuerl.data import MixedReplayBuffer
    from tissuerl.frames import CAMERA

    buffers = MixedReplayBuffer(seed=0, frame=CAMERA)
    summary = load_stereo(recording.demonstration.path, buffer=buffers)
    assert summary.kept == ACTIONS and summary.num_dropped == 0
    assert len(buffers.demos) == ACTIONS and len(buffers.explore) == 0
    td, truth = summary.transitions, recording.truth
    for key in ("tissue_mm", "robot_mm", ("next", "tissue_mm"), ("next", "robot_mm")):
        err = (td[key] - truth[key]).norm(dim=-1)
        assert err.mean() < 0.3 and err.max() < 0.6, (key, err.mean(), err.max())
    act = (td["action"] - truth["action"]).norm(dim=-1)
    assert act.max() < 0.3, act.max()
    assert truth["action"].norm(dim=-1).max() > 0.4  # the wrists did move
    sample = buffers.sample(4)
    assert sample["tissue_mm"].shape == (4, 4, 3) and sample["action"].shape == (4, 2, 3)


def test_an_image_frame_buffer_is_refused(recording):
    from tissuerl.data import MixedReplayBuffer

    buffers = MixedReplayBuffer(seed=0)
    with pytest.raises(ValueError, match="frame=CAMERA"):
        load_stereo(recording.demonstration.path, buffer=buffers)
    assert len(buffers) == 0


def test_an_altered_embedded_calibration_fails_its_checksum(copy):
    def edit(d):
        d["stereo"]["calibration"]["T"][0] = -8.5  # a plausible, wrong baseline

    edit_sidecar(copy, edit)
    with pytest.raises(DemoError, match=r"stereo.calibration.*calibration_checksum"):
        load_stereo(copy)


def test_a_calibration_that_is_no_camera_is_named(copy):
    def edit(d):
        d["stereo"]["calibration"]["R"] = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]

    edit_sidecar(copy, edit)
    with pytest.raises(DemoError, match=r"'stereo.calibration'.*R must be a rotation"):
        load_stereo(copy)


def test_a_sidecar_without_any_calibration_is_refused(copy):
    def edit(d):
        d["stereo"]["calibration"] = d["stereo"]["calibration_file"] = None

    edit_sidecar(copy, edit)
    with pytest.raises(DemoError, match="names no calibration"):
        load_stereo(copy)


def test_a_replaced_or_missing_calibration_file_is_refused(copy, recording):
    cal = recording.demonstration.metadata.stereo.calibration
    other = dataclasses.replace(cal, T=np.array([-9.0, 0.0, 0.0]))
    other.save(copy.parent / CALIBRATION_FILE)
    with pytest.raises(DemoError, match="not the one this demonstration was recorded with"):
        load_stereo(copy)
    (copy.parent / CALIBRATION_FILE).unlink()
    with pytest.raises(DemoError, match="no calibration file"):
        load_stereo(copy)
    # The caller may name the calibration explicitly (e.g. after recalibrating).
    assert load_stereo(copy, calibration=cal).kept == ACTIONS


def test_a_calibration_for_another_image_size_is_refused(copy, recording):
    cal = recording.demonstration.metadata.stereo.calibration
    small = dataclasses.replace(cal, image_size=(320, 240))
    with pytest.raises(DemoError, match="calibration is for 320x240 images.*644x482"):
        load_stereo(copy, calibration=small)

    def edit(d):
        d["stereo"]["view_width"] = 600

    edit_sidecar(copy, edit)
    with pytest.raises(DemoError, match=r"'stereo.view_width'.*1200x482 frame.*1288x482"):
        load_stereo(copy)


def test_a_truncated_file_is_refused(copy):
    data = copy.read_bytes()
    copy.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(DemoError, match="truncated"):
        load_stereo(copy)


def _rewrite(src, dst, transform, num_frames=None):
    """A new, internally consistent recording of ``src``'s frames (the first ``num_frames``)
    passed through ``transform``."""
    demo = Demonstration(src)
    m = demo.metadata
    stereo = dataclasses.replace(m.stereo, calibration_file=None)
    with DemoRecorder(
        dst, fps=m.fps, control_period=m.control_period, classes=m.classes, stereo=stereo
    ) as rec:
        for i, frame in enumerate(demo.frames()):
            if num_frames is not None and i == num_frames:
                break
            rec.write(transform(frame, m.stereo.view_width))
    return dst


def test_swapped_views_are_detected(recording, tmp_path):
    def swap(frame, w):
        left, right = split_views(frame, w)
        return join_views(right, left)

    src = recording.demonstration.path
    path = _rewrite(src, tmp_path / "swapped.mkv", swap, num_frames=5)
    with pytest.raises(DemoError, match="views are swapped.*negative disparity"):
        load_stereo(path)
    # The same frames as recorded load (the check does not refuse a good file).
    assert load_stereo(_rewrite(src, tmp_path / "good.mkv", lambda f, w: f, num_frames=5)).kept == 4


def test_a_two_dimensional_sidecar_is_refused_by_the_stereo_loader_and_vice_versa(
    recording, tmp_path
):
    tissue = [np.array([[200.0, 200], [300, 200], [200, 300], [300, 300]])] * 3
    robot = [np.array([[150.0, 250], [350, 250]])] * 3
    flat = record_synthetic(tmp_path / "flat.mkv", tissue, robot)
    with pytest.raises(DemoError, match="single-view.*load_demonstrations"):
        load_stereo(flat)
    with pytest.raises(DemoError, match="stereo demonstration.*load_stereo_demonstrations"):
        load_demonstrations(recording.demonstration.path, progress=False, verbose=False)


def test_a_stereo_recorder_refuses_a_single_view(recording, tmp_path):
    m = recording.demonstration.metadata
    with (
        pytest.raises(ValueError, match="both 644x482 views side by side"),
        DemoRecorder(
            tmp_path / "x.mkv", fps=2.0, control_period=0.5, classes=m.classes, stereo=m.stereo
        ) as rec,
    ):
        rec.write(np.zeros((482, 644, 3), np.uint8))
    assert not (tmp_path / "x.mkv").exists()


def test_stereo_info_round_trips_and_checks_itself(recording):
    s = recording.demonstration.metadata.stereo
    d = s.to_dict()
    assert StereoInfo(**{**d, "calibration": s.calibration}) == s
    with pytest.raises(ValueError, match="calibration_checksum"):
        StereoInfo(**{**d, "calibration": s.calibration, "calibration_checksum": "0" * 32})
    with pytest.raises(ValueError, match="unknown stereo layout"):
        StereoInfo(**{**d, "calibration": s.calibration, "layout": "top_bottom"})


def test_the_command_line_inspects_and_loads_a_stereo_demo(recording, capsys):
    from tissuerl.demos.cli import main

    path = str(recording.demonstration.path)
    assert main(["inspect", path]) == 0
    out = capsys.readouterr().out
    assert "stereo: side_by_side, two 644x482 views, task tissue3d" in out
    assert "baseline 8.00 mm" in out and "error: start" in out
    assert main(["load", path]) == 0
    assert f"{ACTIONS} transitions kept, 0 dropped" in capsys.readouterr().out


def test_the_command_line_records_a_stereo_task(tmp_path, capsys):
    from tissuerl.demos.cli import main

    out = tmp_path / "demos3d"
    args = ["record", str(out), "--task", "tissue3d", "--num", "1", "--max-actions", "2"]
    assert main(args) == 0
    assert "recorded 1 stereo demonstrations" in capsys.readouterr().out
    m = Demonstration(out / "stereo_000.mkv").metadata
    assert m.is_stereo and m.num_frames == 3 and (out / CALIBRATION_FILE).is_file()
    assert torch.as_tensor(m.stereo.targets_mm).shape == (4, 3)


def test_a_marker_hidden_in_one_view_drops_the_transitions_over_it(recording, tmp_path):
    from tissuerl.vision import project

    cal = recording.demonstration.metadata.stereo.calibration
    hidden = 5
    u, v = project(cal, recording.truth["tissue_mm"][hidden, :1].numpy(), "right")[0]

    def cover(frame, w):
        frame = frame.copy()
        if cover.index == hidden:  # a black patch over tissue point 0 in the right view
            r, c = int(round(v)), w + int(round(u))
            frame[r - 15 : r + 16, c - 15 : c + 16] = 0
        cover.index += 1
        return frame

    cover.index = 0
    path = _rewrite(recording.demonstration.path, tmp_path / "hidden.mkv", cover)
    summary = load_stereo(path)
    assert summary.dropped == {"untriangulated": 2} and summary.kept == ACTIONS - 2
    truth = recording.truth[[i for i in range(ACTIONS) if i not in (hidden - 1, hidden)]]
    err = (summary.transitions["tissue_mm"] - truth["tissue_mm"]).norm(dim=-1)
    assert err.mean() < 0.3
