"""Loading demonstrations: sampling, labels, drops, refusals and the summary, on synthetic videos.

Every video here is drawn by the vision tests' renderer (no simulator, no OpenGL) and written to
disk with :class:`~tissuerl.demos.DemoRecorder`, so each test reads real files in well under a
second. ``test_loading.py`` checks the round trip against the simulator's truth.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.demos import DemoError, Demonstration, load_demonstrations
from tissuerl.demos.loading import track_demonstration
from tissuerl.vision.synthetic import render_scene

from .conftest import record_synthetic

# Four tissue points and two wrists, far apart (no swap), listed out of raster order.
TISSUE = np.array([[420.0, 380.0], [250.0, 200.0], [300.0, 330.0], [380.0, 200.0]])
ROBOT = np.array([[450.0, 250.0], [200.0, 420.0]])
HIDDEN = np.array([np.nan, np.nan])


def _record(path, tissue_frames, robot_frames=None, **timing):
    """A demonstration of the given marker positions (``record_synthetic``); the wrists stay
    at ``ROBOT`` unless given."""
    robot_frames = [ROBOT] * len(tissue_frames) if robot_frames is None else robot_frames
    return record_synthetic(path, tissue_frames, robot_frames, **timing)


def _still(n: int) -> list[np.ndarray]:
    return [TISSUE.copy() for _ in range(n)]


def _load(paths, **kwargs):
    return load_demonstrations(paths, **{"progress": False, "verbose": False, **kwargs})


def test_transitions_pair_each_sample_with_the_next_and_keep_the_layouts_labels(tmp_path):
    """Each transition is one frame and the next; the robot input is the wrist move between
    them; marker ``i`` is the sidecar layout's marker ``i`` (the layout is not in raster order
    here: labelling by position in the image would permute the points); the buffer gets every
    kept transition and the summary says what was read."""
    tissue = [TISSUE + [2.0 * i, -1.0 * i] for i in range(11)]
    robot = [ROBOT + [6.0 * i, -3.0 * i] for i in range(11)]
    path = _record(tmp_path / "moving.mkv", tissue, robot)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    summary = _load(path, buffer=buffer)
    td = summary.transitions
    assert td.batch_size == torch.Size([10]) and summary.kept == 10
    np.testing.assert_allclose(td["tissue_px"].numpy(), np.stack(tissue[:10]), atol=0.3)
    np.testing.assert_allclose(td["next", "tissue_px"].numpy(), np.stack(tissue[1:]), atol=0.3)
    np.testing.assert_allclose(td["robot_px"].numpy(), np.stack(robot[:10]), atol=0.3)
    np.testing.assert_allclose(td["next", "robot_px"].numpy(), np.stack(robot[1:]), atol=0.3)
    np.testing.assert_allclose(td["action"].numpy(), [[[6.0, -3.0]] * 2] * 10, atol=0.3)
    assert summary.buffer is buffer and len(buffer) == 10
    assert torch.equal(buffer.storage[:]["action"], td["action"])
    f = summary.files[0]
    assert (f.frames, f.frames_per_period, f.kept, f.dropped) == (11, 1, 10, {})
    assert summary.frames_read == 11


def test_a_longer_control_period_samples_every_kth_frame_and_a_fractional_one_is_refused(
    tmp_path,
):
    """At twice the sidecar's period every second frame is a sample, and the input spans two
    frames; a period that is not a whole number of frames is refused naming the file."""
    robot = [ROBOT + [4.0 * i, 0.0] for i in range(11)]
    path = _record(tmp_path / "slow.mkv", _still(11), robot)
    summary = _load(path, control_period=1.0)
    assert summary.files[0].frames_per_period == 2 and summary.kept == 5
    np.testing.assert_allclose(
        summary.transitions["action"][:, 0].numpy(), [[8.0, 0.0]] * 5, atol=0.3
    )
    with pytest.raises(DemoError, match="whole number of frames") as err:
        _load(path, control_period=0.75)
    assert str(err.value).startswith(str(path))


def test_an_unknown_colour_class_is_refused_naming_the_file_and_the_classes(tmp_path):
    path = _record(tmp_path / "classes.mkv", _still(3))
    with pytest.raises(DemoError) as err:
        _load(path, tissue_class="tissues")
    assert str(err.value) == (
        f"{path}: no colour class 'tissues'; the sidecar has ['tissue', 'robot']"
    )


def test_two_control_periods_are_enough_and_fewer_are_refused_with_the_count(tmp_path):
    """Three frames at one per period hold two periods: they load. Four frames at two per
    period do not, and the message says how many frames two periods need."""
    three = _record(tmp_path / "three.mkv", _still(3))
    assert _load(three).kept == 2
    four = _record(tmp_path / "four.mkv", _still(4))
    with pytest.raises(DemoError, match=re.escape("two control periods (5 frames at 2 per")):
        _load(four, control_period=1.0)


def test_a_single_kept_transition_reaches_the_buffer_and_none_leaves_it_untouched(tmp_path):
    one = _record(tmp_path / "one.mkv", [TISSUE, TISSUE, np.vstack([TISSUE[:3], HIDDEN])])
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    summary = _load(one, buffer=buffer)
    assert summary.kept == 1 and summary.dropped == {"occluded": 1} and len(buffer) == 1
    none = _record(tmp_path / "none.mkv", [TISSUE, np.vstack([TISSUE[:3], HIDDEN]), TISSUE])
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    summary = _load(none, buffer=empty)
    assert summary.kept == 0 and summary.dropped == {"occluded": 2} and len(empty) == 0


def test_two_wrists_passing_close_are_a_possible_swap_too(tmp_path):
    """The separation check applies to every class, the two wrists included: wrists 17 px
    apart in frame 5 drop the two transitions around it (a wrist label swap would teach the
    model that arm 0 moved the tissue arm 1 moved)."""
    robot = [np.array([[250.0 + 10 * i, 400.0], [350.0 - 10 * i, 417.0]]) for i in range(11)]
    summary = _load(_record(tmp_path / "wrists.mkv", _still(11), robot))
    assert summary.dropped == {"swap": 2} and summary.kept == 8
    apart = [np.array([[250.0 + 10 * i, 400.0], [350.0 - 10 * i, 460.0]]) for i in range(11)]
    assert _load(_record(tmp_path / "apart.mkv", _still(11), apart)).num_dropped == 0


def test_jumps_are_judged_per_marker_and_across_an_occlusion(tmp_path):
    """The jump check is per marker: all four points moving 20 px in one frame (each under
    ``max_jump_px``) is a fast move, not a swap. A marker that reappears after an occlusion
    25 px from where it was last seen is judged against that last position, and the
    transition starting at its reappearance is dropped as a possible swap."""
    fast = _still(6) + [TISSUE + [20.0, 0.0] for _ in range(5)]
    summary = _load(_record(tmp_path / "fast.mkv", fast))
    assert summary.num_dropped == 0 and summary.kept == 10
    back = _still(5) + [np.vstack([HIDDEN, TISSUE[1:]])]
    back += [TISSUE + [[25.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]] for _ in range(5)]
    summary = _load(_record(tmp_path / "back.mkv", back), max_jump_px=20.0)
    # transitions 4 and 5 span the occluded frame 5; 6 starts where the marker leapt
    assert summary.dropped == {"occluded": 2, "swap": 1}, summary.dropped


def test_the_separation_threshold_is_the_callers(tmp_path):
    """``min_separation_px`` is passed to the tracking: points 16 px apart are kept at 10."""
    frames = [
        np.array([[250.0 + 10 * i, 200.0], [350.0 - 10 * i, 216.0], *TISSUE[2:]]) for i in range(11)
    ]
    path = _record(tmp_path / "cross.mkv", frames)
    assert _load(path).dropped == {"swap": 2}
    assert _load(path, min_separation_px=10.0).num_dropped == 0


def test_by_default_a_progress_bar_is_shown_and_the_summary_printed(tmp_path, capsys, monkeypatch):
    """The defaults show a bar over all frames of all files (``tracking demonstrations``, in
    frames, counting to the total) and print the summary; ``progress=False, verbose=False``
    prints nothing."""
    import tqdm.auto

    real = tqdm.auto.tqdm  # drawn at every update, not on tqdm's timer
    monkeypatch.setattr(tqdm.auto, "tqdm", lambda **kw: real(**kw, mininterval=0, miniters=1))
    # Neither tqdm's monitor thread nor its cross-process lock (a semaphore shared with every
    # forked process): mutmut's forked workers hang on either once another process holds it.
    monkeypatch.setattr(real, "monitor_interval", 0)
    monkeypatch.setattr(real, "_lock", threading.RLock(), raising=False)
    a = _record(tmp_path / "a.mkv", _still(5))
    b = _record(tmp_path / "b.mkv", _still(6))
    summary = load_demonstrations([a, b])
    out, err = capsys.readouterr()
    assert out == str(summary) + "\n"
    assert re.search(r"(^|\r)tracking demonstrations: ", err), err
    assert "11/11" in err and "frame/s" in err
    _load([a, b])
    assert capsys.readouterr() == ("", "")


def test_the_summary_lists_every_file_with_its_drops_by_reason(tmp_path):
    clean = _record(tmp_path / "clean.mkv", _still(11))
    bad = _still(11)
    bad[2] = np.vstack([TISSUE[:3], HIDDEN])  # occluded: transitions 1 and 2
    for i in range(7, 11):
        bad[i] = TISSUE + [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [25.0, 0.0]]  # leap at 7
    bad_path = _record(tmp_path / "bad.mkv", bad)
    assert str(_load(clean)).splitlines()[0] == (
        "1 demonstration(s): 11 frames read, 10 transitions kept, 0 dropped"
    )
    summary = _load([clean, bad_path], max_jump_px=20.0)
    assert str(summary).splitlines() == [
        "2 demonstration(s): 22 frames read, 16 transitions kept, 4 dropped (occluded: 2, swap: 2)",
        f"  {clean}: 11 frames, every 1, 10 kept, 0 dropped",
        f"  {bad_path}: 11 frames, every 1, 6 kept, 4 dropped (occluded: 2, swap: 2)",
    ]


def test_files_of_one_task_load_together_and_of_two_tasks_are_refused(tmp_path):
    """Two files with the same counts give one set of transitions; a file with another number
    of wrists is refused, with both counts and what to do."""
    a = _record(tmp_path / "a.mkv", _still(3))
    b = _record(tmp_path / "b.mkv", _still(4))
    assert _load([a, b]).kept == 5
    one_arm = _record(tmp_path / "one_arm.mkv", _still(3), [ROBOT[:1]] * 3)
    with pytest.raises(DemoError, match=r"4 tissue / 1 robot differ from .*a\.mkv's; load "
                       r"demonstrations of one task together$"):  # fmt: skip
        _load([a, one_arm])


def test_a_missing_file_says_so_and_a_bag_is_read_as_a_bag_whatever_its_case(tmp_path):
    """No file at all, or a missing one, is refused in words; ``.bag`` (any case) is read as a
    ROS bag, with the same transitions as its video."""
    from tissuerl.demos import demo_to_bag

    with pytest.raises(ValueError, match=r"^load_demonstrations needs at least one file$"):
        _load([])

    missing = tmp_path / "missing.mkv"
    with pytest.raises(DemoError) as err:
        _load(missing)
    assert str(err.value) == f"{missing}: no such file"
    video = _record(tmp_path / "run.mkv", [TISSUE + [3.0 * i, 0.0] for i in range(4)])
    bag = demo_to_bag(video, tmp_path / "RUN.BAG")
    from_bag, from_video = _load(bag), _load(video)
    assert from_bag.kept == from_video.kept == 3
    assert (from_bag.transitions == from_video.transitions).all()


def test_track_demonstration_checks_each_frame_and_counts_progress(tmp_path):
    """The public tracking step refuses a frame of another size than the sidecar's, naming the
    file, the frame and both sizes; it advances a progress bar by one per frame, and no frames
    give empty tracks."""
    path = _record(tmp_path / "t.mkv", _still(3))
    meta = Demonstration(path).metadata
    frames = [render_scene(TISSUE, ROBOT) for _ in range(3)]

    class Bar:
        n = 0

        def update(self, k):
            self.n += k

    bar = Bar()
    tracked = track_demonstration(frames, meta, path=path, progress=bar)
    assert bar.n == 3 and tracked.positions["tissue"].shape == (3, 4, 2)
    assert track_demonstration(frames, meta, path=path).bad["lost"].tolist() == [False] * 3
    empty = track_demonstration([], meta, path=path)
    assert empty.positions["tissue"].shape == (0, 0, 2) and len(empty.bad["swap"]) == 0
    small = np.zeros((100, 200, 3), np.uint8)
    with pytest.raises(DemoError) as err:
        track_demonstration([frames[0], small], meta, path=path)
    assert str(err.value) == f"{path}: frame 1 is 200x100, the sidecar says 644x482"


def _transitions(n: int = 3) -> TensorDict:
    from tissuerl.demos.loading import KEYS

    td = TensorDict({}, batch_size=[n])
    for key in KEYS:
        td.set(key, torch.zeros(n, 4 if "tissue_px" in key else 2, 2))
    return td


@pytest.mark.parametrize("key", ["tissue_px", ("next", "robot_px")])
def test_the_last_check_refuses_non_finite_or_misshapen_transitions(key) -> None:
    """The last guard before transitions reach a buffer: a NaN (a marker never seen) names the
    file, or every file when several were loaded, and a transition of the wrong type or shape
    is an internal error; a model trained on either would learn NaNs or mislabelled axes."""
    from tissuerl.demos.loading import FileSummary, _validate

    one = [FileSummary(Path("a.mkv"), 10, 2, 3, {})]
    two = [*one, FileSummary(Path("b.mkv"), 10, 2, 3, {})]
    _validate(_transitions(), one)  # finite, float32, [N, X, 2]: accepted
    td = _transitions()
    td.get(key)[1, 0, 0] = float("nan")
    with pytest.raises(DemoError, match=rf"^a\.mkv: non-finite {re.escape(str(key))} in kept") as e:
        _validate(td, one)
    assert e.value.path == Path("a.mkv")
    with pytest.raises(DemoError, match=r"^a\.mkv, b\.mkv: non-finite"):
        _validate(td, two)
    for bad in (torch.zeros(3, 4, 2, dtype=torch.float64), torch.zeros(3, 8), torch.zeros(3, 4, 3)):
        td = _transitions()
        td.set(key, bad)
        with pytest.raises(RuntimeError, match=r"^internal error: transitions\["):
            _validate(td, one)
