"""Loading demonstrations from the video alone: round trip against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.demos import DemoError, Demonstration, load_demonstrations

from .conftest import FRAMES_PER_PERIOD, STEPS, record_synthetic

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
    m = demo.metadata
    text = repr(demo)
    assert text.startswith("Demonstration(") and repr(str(demo.path)) in text
    assert f"{m.num_frames} frames" in text and f"{m.width}x{m.height}" in text
    assert f"{m.fps:g} fps" in text and "'scripted-sim'" in text
    frames = list(demo.frames())
    assert len(frames) == demo.metadata.num_frames == STEPS * FRAMES_PER_PERIOD + 1
    assert frames[0].shape == (demo.metadata.height, demo.metadata.width, 3)
    assert demo.metadata.source == "scripted-sim"
    assert demo.metadata.fps == FRAMES_PER_PERIOD / demo.metadata.control_period


def _synthetic(path, tissue_frames, robot_frames=None):
    """A synthetic demonstration: one frame per control period."""
    return record_synthetic(path, tissue_frames, robot_frames or [SYNTH_ROBOT] * len(tissue_frames))


SYNTH_TISSUE = np.array([[250.0, 200.0], [380.0, 200.0], [300.0, 330.0], [420.0, 380.0]])
SYNTH_ROBOT = np.array([[200.0, 420.0], [450.0, 250.0]])


def test_a_jump_no_marker_makes_in_a_frame_is_dropped_as_a_swap(tmp_path):
    """One marker leaps 25 px in one frame, far from the others: with ``max_jump_px=20``
    that is taken for a label swap and the transitions around it are dropped.

    The leap stays inside the tracker's gate (30 px), so only the jump check can notice it.
    Without that check a tracker that hands a label to another blob (or to a reflection)
    yields transitions with a tissue velocity that never happened, and the model learns it.
    The same video with ``max_jump_px=30`` keeps every transition, with the leap in it.
    """
    frames = [SYNTH_TISSUE.copy() for _ in range(11)]
    for i in range(5, 11):
        frames[i][0] += [25.0, 0.0]  # between frames 4 and 5
    path = _synthetic(tmp_path / "jump.mkv", frames)
    strict = load_demonstrations(path, max_jump_px=20.0, progress=False, verbose=False)
    assert strict.dropped == {"swap": 2}  # transitions 4 (frames 4-5) and 5 (frames 5-6)
    assert strict.kept == 8
    velocity = strict.transitions["next", "tissue_px"] - strict.transitions["tissue_px"]
    assert velocity.abs().max() < 0.5  # the leap is in no kept transition
    loose = load_demonstrations(path, max_jump_px=30.0, progress=False, verbose=False)
    assert loose.num_dropped == 0 and loose.kept == 10
    leap = loose.transitions["next", "tissue_px"][4, 0] - loose.transitions["tissue_px"][4, 0]
    np.testing.assert_allclose(leap.numpy(), [25.0, 0.0], atol=0.5)


def test_files_with_different_point_counts_are_refused_by_name(tmp_path):
    """Demonstrations of different tasks (4 vs 3 tissue points) cannot be mixed.

    Without the check the user gets numpy's "all the input array dimensions ... must match"
    from deep inside concatenation, naming no file, or a buffer of mixed shapes.
    """
    four = _synthetic(tmp_path / "four.mkv", [SYNTH_TISSUE] * 5)
    three = _synthetic(tmp_path / "three.mkv", [SYNTH_TISSUE[:3]] * 5)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    with pytest.raises(DemoError, match="point counts 3 tissue / 2 robot") as err:
        load_demonstrations([four, three], buffer, progress=False, verbose=False)
    assert "three.mkv" in str(err.value) and "four.mkv" in str(err.value)
    assert "one task" in str(err.value)
    assert len(buffer) == 0
    # Each file alone loads.
    assert load_demonstrations(three, progress=False, verbose=False).kept == 4
