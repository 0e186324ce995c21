"""The worlds behind the fake Raven: one protocol, one renderer, markers where they are drawn."""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.hardware.fake import FakeWorld, World
from tissuerl.hardware.fake.node import make_world
from tissuerl.hardware.fake.world import hide_markers, marker_names
from tissuerl.vision.synthetic import BACKGROUND_RGB, render_scene


def test_marker_names_and_hiding() -> None:
    names = marker_names(2, 3)
    assert names == ["wrist0", "wrist1", "tissue0", "tissue1", "tissue2"]
    markers = np.arange(10.0).reshape(5, 2)
    hidden = hide_markers(markers, names, {"wrist1", "tissue2"})
    assert np.isnan(hidden[[1, 4]]).all() and np.isfinite(hidden[[0, 2, 3]]).all()
    assert np.isfinite(markers).all()  # a copy


def test_kinematic_world_is_a_world_drawn_by_the_shared_renderer() -> None:
    world = make_world("kinematic")
    assert isinstance(world, FakeWorld) and isinstance(world, World)
    pos = world.home_um + np.array([[800.0, -400, 0], [-600, 200, 0]])
    markers = world.markers(pos)
    expected = render_scene(markers[2:], markers[:2], lattice=False)
    np.testing.assert_array_equal(world.render(pos), expected)
    # an occluded wrist: neither its disc nor its gripper is drawn, the rest unchanged
    hidden = world.render(pos, occluded={"wrist0"})
    u, v = np.round(markers[0]).astype(int)
    np.testing.assert_array_equal(hidden[v, u], BACKGROUND_RGB)
    colours = [(0, 0, 255)] + [(0, 255, 0)] * 4  # the other markers are still drawn
    for (u, v), rgb in zip(np.round(markers[1:]).astype(int), colours, strict=True):
        np.testing.assert_array_equal(hidden[v, u], rgb)
    assert (hidden != world.render(pos)).any(axis=2).sum() > 200  # disc and gripper, pixels
    with pytest.raises(ValueError, match="kinematic"):
        make_world("toy")


def test_kinematic_world_tracks_within_a_tenth_of_a_pixel() -> None:
    vision = pytest.importorskip("tissuerl.vision")
    world = FakeWorld()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        pos = world.home_um + rng.uniform(-3000, 3000, (2, 3))
        markers = world.markers(pos)
        tracker = vision.MarkerTracker()
        tracker.reset(expected={"robot": markers[:2], "tissue": markers[2:]})
        found = tracker.track(world.render(pos)).measured
        error = np.concatenate([found["robot"], found["tissue"]]) - markers
        worst = max(worst, np.abs(error).max())
    assert worst < 0.1  # 0.057 px at most over 40 poses; 0.09 px with the old drawing


def test_render_scene_skips_nan_markers() -> None:
    tissue = np.array([[200.0, 200.0], [np.nan, np.nan]])
    robot = np.array([[400.0, 300.0]])
    with_nan = render_scene(tissue, robot, lattice=False)
    np.testing.assert_array_equal(with_nan, render_scene(tissue[:1], robot, lattice=False))
    # the lattice is laid around the visible points only
    np.testing.assert_array_equal(render_scene(tissue, robot), render_scene(tissue[:1], robot))
    bare = render_scene(np.full((2, 2), np.nan), np.full((1, 2), np.nan))
    assert (bare == BACKGROUND_RGB).all()


@pytest.mark.slow
def test_sim_world_is_a_world_and_draws_its_own_lattice() -> None:
    pytest.importorskip("tissuerl.envs")
    world = make_world("sim")
    try:
        assert isinstance(world, World)
        vision = pytest.importorskip("tissuerl.vision")
        markers = world.markers()
        tracker = vision.MarkerTracker()
        tracker.reset(expected={"robot": markers[:2], "tissue": markers[2:]})
        found = tracker.track(world.render()).measured
        error = np.concatenate([found["robot"], found["tissue"]]) - markers
        assert np.abs(error).max() < 0.1  # 0.03 to 0.05 px at rest and after moves
    finally:
        world.close()


@pytest.mark.parametrize("task", ["surface", "occlusion"])
def test_sim_world_simulates_the_named_task(task: str) -> None:
    """``--world sim --task NAME``: the fake Raven's tissue is that task's (friction holds
    the surface task's sheet against a move the paper's follows)."""
    envs = pytest.importorskip("tissuerl.envs")
    world, paper = make_world("sim", task=task), make_world("sim")
    try:
        assert world.task.config == envs.task_entry(task).config
        pos = world.home_um.copy()
        pos[0, 0] += 300.0  # 0.3 mm
        moved = []
        for w in (world, paper):
            before = w.markers(w.home_um)[2:]
            w.advance(pos, 0.5)
            moved.append(np.abs(w.markers(pos)[2:] - before).max())
        assert np.isfinite(moved).all() and moved[1] > 0.05
        if task == "surface":
            assert moved[0] < 0.5 * moved[1]
    finally:
        world.close()
        paper.close()


def test_sim_world_3d_lifts_with_arm_z_and_is_tracked_in_both_views() -> None:
    """``--world sim --task tissue3d``: arm x, y and z move the grippers (z up lifts them
    towards the camera, -z in its frame); both MuJoCo views track back to the exact mm."""
    envs = pytest.importorskip("tissuerl.envs")
    vision = pytest.importorskip("tissuerl.vision")
    from tissuerl.envs.stereo_env import task_stereo_calibration, task_stereo_config
    from tissuerl.hardware.fake import SimWorld3D, StereoWorld

    with pytest.raises(ValueError, match="rendered by MuJoCo"):
        make_world("sim", "raster", task="tissue3d")
    world = make_world("sim", task="tissue3d")
    try:
        assert isinstance(world, SimWorld3D) and isinstance(world, StereoWorld)
        assert world.task.config == envs.task_entry("tissue3d").config
        start = world.markers()
        assert start.shape == (6, 3)
        move_um = np.array([[1000.0, -2000.0, 3000.0], [2000.0, 1000.0, 0.0]])
        pos = world.home_um + move_um
        # arm 0's base frame is the world's, arm 1's turned half a turn about z; camera
        # frame: x right, y down (world -y), z forward (world -z)
        np.testing.assert_allclose(
            world.wrist_mm(pos) - world.rest_wrist_mm, [[1, 2, -3], [-2, 1, 0]], atol=1e-9
        )
        config = world.task.config
        tracker = vision.StereoTracker(task_stereo_calibration(config), task_stereo_config(config))
        tracker.reset(expected_mm={"robot": start[:2], "tissue": start[2:]})
        for _ in range(10):
            world.advance(pos, 0.1)
            seen = tracker.update(*world.render_pair(pos))
        now = world.markers()
        np.testing.assert_allclose(now[:2], world.wrist_mm(pos), atol=0.05)
        assert now[0, 2] < start[0, 2] - 2.5  # lifted: nearer the camera
        assert np.abs(now[2:] - start[2:]).max() > 0.5  # the sheet came along
        measured = np.concatenate([seen.measured_mm["robot"], seen.measured_mm["tissue"]])
        assert np.abs(measured - now).max() < 0.5  # 0.08 mm wrists, 0.17 mm tissue at most
        left, right = world.render_pair(pos, occluded={"wrist0"})
        assert left.shape == right.shape == (482, 644, 3)
        hidden = tracker.update(left, right)
        assert hidden.triangulated["robot"].tolist() == [False, True]
    finally:
        world.close()
