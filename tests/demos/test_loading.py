"""Loading demonstrations from the video alone: round trip against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.demos import DemoError, Demonstration, load_demonstrations

from .conftest import FRAMES_PER_PERIOD, STEPS

KEYS = ("tissue_px", "robot_px", "action", ("next", "tissue_px"), ("next", "robot_px"))


def test_round_trip_matches_ground_truth_within_half_a_pixel(scripted):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    summary = load_demonstrations([scripted.demonstration.path], buffer, progress=False)
    truth = scripted.truth
    assert summary.kept == STEPS == truth.shape[0]
    assert summary.num_dropped == 0
    assert summary.frames_read == STEPS * FRAMES_PER_PERIOD + 1
    assert len(buffer) == STEPS
    td = summary.transitions
    worst = 0.0
    for key in KEYS:
        assert td[key].dtype == torch.float32
        assert td[key].shape == truth[key].shape
        worst = max(worst, (td[key] - truth[key]).abs().max().item())
    assert worst < 0.5, f"worst deviation from the simulator {worst:.3f} px"
    # Velocities by differences match too, and the wrists really moved.
    dv = (td["next", "tissue_px"] - td["tissue_px"]) - (
        truth["next", "tissue_px"] - truth["tissue_px"]
    )
    assert dv.abs().max() < 0.5
    assert truth["action"].abs().max() > 1.0
    stored = buffer.storage[:]
    assert torch.equal(stored["action"], td["action"])


def test_summary_is_printed(scripted, capsys):
    load_demonstrations(scripted.demonstration.path, progress=False)
    out = capsys.readouterr().out
    assert f"{STEPS} transitions kept, 0 dropped" in out
    assert "demo.mkv" in out


def test_longer_control_period_samples_every_kth_frame(scripted):
    period = scripted.demonstration.metadata.control_period
    summary = load_demonstrations(
        scripted.demonstration.path, control_period=2 * period, progress=False, verbose=False
    )
    assert summary.files[0].frames_per_period == 2 * FRAMES_PER_PERIOD
    assert summary.kept == STEPS // 2
    truth = scripted.truth
    np.testing.assert_allclose(
        summary.transitions["next", "robot_px"][0], truth["next", "robot_px"][1], atol=0.5
    )
    with pytest.raises(DemoError, match="whole number of frames") as err:
        load_demonstrations(scripted.demonstration.path, control_period=0.3, progress=False)
    assert "demo.mkv" in str(err.value)


def test_occluded_markers_are_dropped_and_counted_never_interpolated(scripted, tmp_path):
    from tissuerl.demos import DemoRecorder

    src = scripted.demonstration
    meta = src.metadata
    k = FRAMES_PER_PERIOD
    # Tissue point 1 painted over in frame 9 (inside transition 4) and in frames 16-17
    # (16 ends transition 7 and starts 8): transitions 4, 7 and 8 must go.
    hidden = {9, 16, 17}
    expect_dropped = {j for j in range(STEPS) if any(j * k <= i <= (j + 1) * k for i in hidden)}
    assert expect_dropped == {4, 7, 8}
    path = tmp_path / "occluded.mkv"
    with DemoRecorder(
        path,
        fps=meta.fps,
        control_period=meta.control_period,
        classes=meta.classes,
        layout=meta.layout,
        targets=meta.targets,
        source="test",
    ) as rec:
        for i, frame in enumerate(src.frames()):
            if i in hidden:
                frame = frame.copy()
                # Where the marker is, to within the few pixels it moves in half a period.
                u, v = scripted.truth["tissue_px"][i // k][1].round().int().tolist()
                frame[v - 12 : v + 13, u - 12 : u + 13] = (60, 60, 60)
            rec.write(frame)
    summary = load_demonstrations(path, progress=False, verbose=False)
    assert summary.dropped == {"occluded": len(expect_dropped)}
    assert summary.kept == STEPS - len(expect_dropped)
    kept = [j for j in range(STEPS) if j not in expect_dropped]
    for key in KEYS:
        err = (summary.transitions[key] - scripted.truth[key][kept]).abs().max()
        assert err < 0.5


def test_nothing_is_written_to_the_buffer_when_a_file_fails(scripted, tmp_path):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    with pytest.raises(DemoError, match="missing.mkv"):
        load_demonstrations(
            [scripted.demonstration.path, tmp_path / "missing.mkv"], buffer, progress=False
        )
    assert len(buffer) == 0


def test_demonstration_repr_and_frames(scripted):
    demo = Demonstration(scripted.demonstration.path)
    assert "12" not in repr(demo) or "frames" in repr(demo)
    frames = list(demo.frames())
    assert len(frames) == demo.metadata.num_frames == STEPS * FRAMES_PER_PERIOD + 1
    assert frames[0].shape == (demo.metadata.height, demo.metadata.width, 3)
    assert demo.metadata.source == "scripted-sim"
    assert demo.metadata.fps == FRAMES_PER_PERIOD / demo.metadata.control_period
