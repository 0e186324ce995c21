"""Stereo demonstrations in two files, one lossless FFV1 video per view (sidecar format 4).

One scripted demonstration (10 actions of the Jacobian servo on ``tissue3d``, real MuJoCo
renders) is recorded in the two-file layout per module; tests rewrite or damage copies of it.
"""

from __future__ import annotations

import dataclasses
import json
import shutil

import cv2
import numpy as np
import pytest

from tissuerl.demos import (
    DemoError,
    DemoMetadata,
    DemoRecorder,
    StereoDemonstration,
    StereoRecorder,
    frame_checksum,
    join_views,
    load_demonstrations,
    record_stereo_demos,
    sidecar_path,
)
from tissuerl.demos.metadata import SidecarFieldError, check_sidecar
from tissuerl.demos.schema import TWO_FILES_FORMAT_VERSION
from tissuerl.demos.stereo import CALIBRATION_FILE
from tissuerl.demos.views import view_paths

from .conftest import edit_sidecar, load_stereo

ACTIONS = 10


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("two_files")
    (rec,) = record_stereo_demos(
        "tissue3d", seeds=[0], out_dir=out, max_actions=ACTIONS, layout="two_files"
    )
    return rec


@pytest.fixture
def copy(recording, tmp_path):
    """A copy of the recorded demonstration (both views, sidecar, calibration file)."""
    src = recording.demonstration
    for f in [*src.files, sidecar_path(src.path), src.path.parent / CALIBRATION_FILE]:
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / src.path.name


def _sidecar(path):
    return json.loads(sidecar_path(path).read_text())


def _decode(path):
    """Every frame of a video, RGB, decoded by OpenCV directly (no checksum checks)."""
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    frames = []
    while (got := cap.read())[0]:
        frames.append(cv2.cvtColor(got[1], cv2.COLOR_BGR2RGB))
    cap.release()
    return frames


def test_each_view_is_a_lossless_file_and_the_sidecar_names_both(recording):
    demo = recording.demonstration
    m, s = demo.metadata, demo.metadata.stereo
    assert demo.files == list(view_paths(demo.path).values()) and not demo.path.exists()
    assert [f.name for f in demo.files] == ["stereo_000.left.mkv", "stereo_000.right.mkv"]
    text = sidecar_path(demo.path).read_text()
    raw = json.loads(text)
    assert raw["format_version"] == TWO_FILES_FORMAT_VERSION
    assert raw["file_bytes"] is None and raw["checksums"] is None
    assert DemoMetadata(**check_sidecar(raw)) == m and m.to_json() == text
    assert (s.layout, s.task, m.num_frames, m.width, m.height) == (
        "two_files", "tissue3d", ACTIONS + 1, 1288, 482,
    )  # fmt: skip
    views = {}
    for view, path in zip(("left", "right"), demo.files, strict=True):
        frames = _decode(path)
        entry = raw["stereo"]["views"][view]
        assert entry["file"] == path.name and entry["file_bytes"] == path.stat().st_size
        assert [frame_checksum(f) for f in frames] == entry["checksums"]["frames"]
        assert frames[0].shape == (482, 644, 3)
        views[view] = frames
    assert not np.array_equal(views["left"][0], views["right"][0])
    # The reader gives the same pixels, pair by pair.
    pairs = list(StereoDemonstration(sidecar_path(demo.path)).pairs())
    assert len(pairs) == ACTIONS + 1
    np.testing.assert_array_equal(pairs[4][1], views["right"][4])


def test_both_layouts_load_the_same_transitions(recording, tmp_path):
    demo = recording.demonstration
    summary = load_stereo(demo.path)
    assert summary.kept == ACTIONS and summary.num_dropped == 0
    td, truth = summary.transitions, recording.truth
    for key in ("tissue_mm", "robot_mm", ("next", "tissue_mm"), ("next", "robot_mm")):
        err = (td[key] - truth[key]).norm(dim=-1)
        assert err.mean() < 0.3 and err.max() < 0.6, (key, err.mean(), err.max())
    # The same pairs side by side in one file: the same pixels, so exactly the same
    # transitions (the side-by-side checksums are those of the joined views).
    m = demo.metadata
    stereo = dataclasses.replace(m.stereo, calibration_file=None)
    with StereoRecorder(
        tmp_path / "joined.mkv", stereo=stereo, fps=m.fps, control_period=m.control_period,
        classes=m.classes,
    ) as rec:  # fmt: skip
        sums = []
        for left, right in StereoDemonstration(demo.path).pairs():
            rec.write(left, right)
            sums.append(frame_checksum(join_views(left, right)))
    joined = rec.demonstration
    assert joined.files == [tmp_path / "joined.mkv"]
    assert joined.metadata.stereo.layout == "side_by_side"
    assert joined.metadata.frame_checksums == tuple(sums)
    other = load_stereo(joined.path).transitions
    for key in td.keys(include_nested=True, leaves_only=True):
        assert np.array_equal(other[key].numpy(), td[key].numpy()), key
    assert load_stereo(sidecar_path(demo.path)).kept == ACTIONS  # the sidecar names it too


def test_a_missing_view_file_is_refused(copy):
    (copy.parent / "stereo_000.right.mkv").unlink()
    with pytest.raises(DemoError, match=r"the right view's file .*stereo_000.right.mkv.* missing"):
        load_stereo(copy)


def _rewrite_view(copy, view, frames):
    """Replaces one view's file by a new recording of ``frames`` (its own sidecar dropped)."""
    path = view_paths(copy)[view]
    path.unlink()
    m = DemoMetadata.read(sidecar_path(copy))
    with DemoRecorder(path, fps=m.fps, control_period=m.control_period, classes=m.classes) as rec:
        for frame in frames:
            rec.write(frame)
    sidecar_path(path).unlink()


def test_view_files_of_other_frame_counts_or_sizes_are_refused(copy):
    pairs = list(StereoDemonstration(copy).pairs())
    _rewrite_view(copy, "right", [r for _, r in pairs[:5]])
    with pytest.raises(DemoError, match=r"do not match frame for frame: .*11 frames of 644x482.*5"):
        load_stereo(copy)
    _rewrite_view(copy, "right", [cv2.resize(r, (320, 240)) for _, r in pairs])
    with pytest.raises(DemoError, match=r"do not match frame for frame: .*11 of 320x240"):
        load_stereo(copy)


def _exchange(a, b):
    tmp = a.with_name("tmp.mkv")
    a.rename(tmp), b.rename(a), tmp.rename(b)


def test_swapped_views_are_refused(copy):
    left, right = view_paths(copy).values()
    _exchange(left, right)
    with pytest.raises(DemoError, match="view files are exchanged.*rename them back"):
        load_stereo(copy)
    _exchange(left, right)
    # Named the other way round in the sidecar, both files verify: the calibration's
    # swap check finds the right camera's images in the left view.
    edit_sidecar(copy, lambda d: d["stereo"]["views"].update(
        left=d["stereo"]["views"]["right"], right=d["stereo"]["views"]["left"]
    ))  # fmt: skip
    with pytest.raises(DemoError, match=r"views are swapped.*negative disparity.*stereo\.views"):
        load_stereo(copy)


def test_a_damaged_view_file_fails_its_checksum(copy):
    right = view_paths(copy)["right"]
    data = bytearray(right.read_bytes())
    data[len(data) // 2] ^= 0xFF
    right.write_bytes(bytes(data))
    with pytest.raises(DemoError, match=r"stereo_000.right.mkv: damaged video or sidecar: frame"):
        load_stereo(copy)


def test_a_view_file_passed_alone_names_its_demonstration(copy):
    with pytest.raises(DemoError, match="the left view of the two-file stereo demonstration"):
        load_stereo(view_paths(copy)["left"])
    with pytest.raises(DemoError, match="stereo demonstration.*load_stereo_demonstrations"):
        load_demonstrations(copy, progress=False, verbose=False)


def _refused(raw, field, problem):
    with pytest.raises(SidecarFieldError, match=problem) as info:
        check_sidecar(raw)
    assert info.value.field == field, info.value


def test_the_schema_takes_two_files_only_as_format_4(recording):
    raw = _sidecar(recording.demonstration.path)
    check_sidecar(raw)
    views = raw["stereo"]["views"]
    cases = [
        ({"stereo": {**raw["stereo"], "layout": "top_bottom"}}, "stereo.layout", "reads"),
        ({"format_version": 3}, "stereo.layout", "format 4 layout"),
        ({"stereo": {**raw["stereo"], "layout": "side_by_side"}}, "stereo.views", "unknown"),
        ({"checksums": {"algorithm": "blake2b-128", "frames": []}}, "checksums", "null"),
        ({"file_bytes": 5}, "file_bytes", "must be null"),
        ({"stereo": {k: v for k, v in raw["stereo"].items() if k != "views"}},
         "stereo.views", "missing"),
        ({"stereo": {**raw["stereo"], "views": {**views, "right": views["left"]}}},
         "stereo.views.right.file", "left view's file too"),
        ({"stereo": {**raw["stereo"], "views": {**views, "right": {**views["right"],
          "checksums": {"algorithm": "blake2b-128", "frames": ["0" * 32]}}}}},
         "stereo.views.right.checksums.frames", "one checksum per frame"),
        ({"format_version": 5}, "format_version", "upgrade tissuerl"),
    ]  # fmt: skip
    for change, field, problem in cases:
        _refused({**raw, **change}, field, problem)


def test_the_command_line_records_inspects_and_loads_two_files(tmp_path, capsys):
    from tissuerl.demos.cli import main

    out = tmp_path / "demos3d"
    args = ["record", str(out), "--task", "tissue3d", "--num", "1", "--max-actions", "2"]
    assert main([*args, "--layout", "two-files"]) == 0
    assert "stereo_000.left.mkv, " in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "stereo_000.left.mkv", "stereo_000.mkv.json", "stereo_000.right.mkv", CALIBRATION_FILE,
    ]  # fmt: skip
    path = str(out / "stereo_000.mkv")
    assert main(["inspect", path]) == 0
    text = capsys.readouterr().out
    assert "stereo: two_files, two 644x482 views, task tissue3d" in text
    assert "files: left stereo_000.left.mkv (" in text and "3 stereo pairs" in text
    assert main(["load", path + ".json"]) == 0
    assert "2 transitions kept, 0 dropped" in capsys.readouterr().out
    assert main(["load", str(out / "stereo_000.left.mkv")]) == 2
    assert "the left view of the two-file" in capsys.readouterr().err
