"""Demonstrations from another camera: the plane homography and loading through it.

The homography is checked against a known one and against MuJoCo's own projections of the
same physical state by the ``paper`` and ``camera`` tasks' cameras; loading through it
against mapping the transitions loaded as recorded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tissuerl.demos import DemoError, demo_homography, homography_error, load_demonstrations
from tissuerl.vision import map_px, plane_homography


def similarity(deg: float, scale: float, shift: tuple[float, float]) -> np.ndarray:
    """A rotation by ``deg`` about the origin, scaled, then shifted (pixels)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[scale * c, -scale * s, shift[0]], [scale * s, scale * c, shift[1]],
                     [0.0, 0.0, 1.0]])  # fmt: skip


def test_a_known_homography_is_recovered_from_six_exact_points():
    """Six labelled markers fix the eight degrees of freedom; a wrong fit (or a transposed
    one) would send demonstrations to the wrong places."""
    true = similarity(25.0, 1.13, (40.0, -12.0))
    true[2, :2] = (2e-4, -1e-4)  # and a perspective part, as a tilted camera gives
    rng = np.random.default_rng(0)
    src = rng.uniform(50, 600, size=(6, 2))
    dst = map_px(true, src)
    fit = plane_homography(src, dst)
    np.testing.assert_allclose(fit / fit[2, 2], true, rtol=1e-4, atol=1e-7)
    other = rng.uniform(0, 644, size=(100, 2))
    np.testing.assert_allclose(map_px(fit, other), map_px(true, other), atol=1e-3)
    # by hand: dst = (H x) / (H x)_z
    x = np.array([*other[0], 1.0])
    hx = true @ x
    np.testing.assert_allclose(map_px(true, other[:1])[0], hx[:2] / hx[2], atol=1e-9)


def test_a_marker_not_seen_stays_not_seen():
    """NaN in, NaN out, and the other points still mapped: a hidden marker must not become a
    position."""
    pts = np.array([[10.0, 20.0], [np.nan, np.nan], [30.0, 40.0]])
    out = map_px(similarity(0.0, 2.0, (1.0, 1.0)), pts)
    assert np.isnan(out[1]).all()
    np.testing.assert_allclose(out[[0, 2]], [[21.0, 41.0], [61.0, 81.0]])


@pytest.mark.parametrize(
    "src, dst, match",
    [
        (np.zeros((3, 2)), np.zeros((3, 2)), "N >= 4"),
        (np.zeros((4, 2)), np.zeros((5, 2)), "same shape"),
        (np.zeros((4, 3)), np.zeros((4, 3)), r"\[N, 2\]"),
        (np.array([[0, 0], [1, 0], [0, 1], [np.nan, 1]]), np.eye(4, 2), "finite"),
        (np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]), np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]),
         "degenerate"),
    ],
)  # fmt: skip
def test_bad_correspondences_are_refused(src, dst, match):
    with pytest.raises(ValueError, match=match):
        plane_homography(src, dst)


def test_map_px_refuses_a_matrix_that_is_not_3x3():
    with pytest.raises(ValueError, match=r"\[3, 3\]"):
        map_px(np.eye(2), [[1.0, 2.0]])


def test_loading_through_a_homography_maps_every_position_and_makes_actions_there(demo_copy):
    """Positions mapped, and actions made as differences of mapped wrist positions (a
    homography is not linear: mapping the recorded displacement would be wrong), with the same
    transitions kept and dropped as without."""
    h = similarity(25.0, 1.13, (40.0, -12.0))
    h[2, :2] = (2e-4, -1e-4)
    plain = load_demonstrations(demo_copy, progress=False, verbose=False)
    mapped = load_demonstrations(demo_copy, homography=h, progress=False, verbose=False)
    a, b = plain.transitions, mapped.transitions
    assert b.shape == a.shape and mapped.files[0].dropped == plain.files[0].dropped
    for key in ("tissue_px", "robot_px", ("next", "tissue_px"), ("next", "robot_px")):
        np.testing.assert_allclose(b[key].numpy(), map_px(h, a[key].numpy()), atol=1e-3)
    want = map_px(h, a["next", "robot_px"].numpy()) - map_px(h, a["robot_px"].numpy())
    np.testing.assert_allclose(b["action"].numpy(), want, atol=1e-3)
    assert not np.allclose(b["action"].numpy(), map_px(h, a["action"].numpy()), atol=1.0)


@pytest.mark.parametrize("bad", [np.eye(2), np.full((3, 3), np.nan)])
def test_a_bad_homography_is_refused_before_any_file_is_read(bad, tmp_path):
    with pytest.raises(ValueError, match="finite \\[3, 3\\]"):
        load_demonstrations(tmp_path / "missing.mkv", homography=bad, progress=False)


def rest_metadata(config):
    """The metadata of a demonstration recorded in ``config``'s scene, with its rest layout."""
    from tissuerl.demos import DemoMetadata
    from tissuerl.envs import TissueTask
    from tissuerl.vision import default_color_classes

    task = TissueTask(config)
    rest = {"tissue": task.rest_tissue_px.tolist(), "robot": task.rest_wrist_px.tolist()}
    task.sim.close()
    classes = default_color_classes(config.num_points, config.num_arms)
    return DemoMetadata(fps=2.0, control_period=0.5, width=config.image_width,
                        height=config.image_height, num_frames=2, classes=classes,
                        extra={"rest_layout": rest})  # fmt: skip


def test_the_rest_state_maps_the_paper_camera_onto_the_shifted_one():
    """The homography from the demonstrations' first frame (the paper camera's rest state) to
    the ``camera`` task's first view maps other settled states of the same tissue within a
    pixel of where MuJoCo's camera sees them (the wrist discs ride 10 mm above the sheet, on
    another plane: about a pixel of parallax shared by the fit); used as recorded they are
    tens of pixels off."""
    from tissuerl.envs import TissueTask, task_entry

    entry = task_entry("camera")
    view = TissueTask(entry.config)
    h = demo_homography(rest_metadata(entry.demo_config()), view.rest_tissue_px,
                        view.rest_wrist_px)  # fmt: skip
    view.sim.close()
    mapped, naive = homography_error("camera", h, states=5, seed=7)
    assert mapped.shape == naive.shape == (5 * 6,)
    assert mapped.max() < 1.0 and mapped.mean() < 0.6, mapped
    assert naive.min() > 10.0, naive
    # the identity maps as recorded: the comparison is between the two cameras' views
    same, _ = homography_error("camera", np.eye(3), states=5, seed=7)
    np.testing.assert_allclose(same, naive)


def test_demo_homography_names_what_the_sidecar_lacks():
    from tissuerl.envs import task_entry

    meta = rest_metadata(task_entry("paper").config)
    rest = meta.extra["rest_layout"]
    tissue, robot = np.asarray(rest["tissue"]), np.asarray(rest["robot"])
    np.testing.assert_allclose(demo_homography(meta, tissue, robot), np.eye(3), atol=1e-9)
    with pytest.raises(DemoError, match="no rest layout of 'robot'"):
        demo_homography(meta.with_(extra={"rest_layout": {"tissue": rest["tissue"]}}), tissue,
                        robot)  # fmt: skip
    with pytest.raises(DemoError, match="rest layout has 4 'tissue' markers, this view 3"):
        demo_homography(meta, tissue[:3], robot)


def test_scripted_demonstrations_record_their_camera_s_view_of_the_rest_state(scripted):
    """The scripted recorder's sidecar holds the rest state as its camera sees it (its demos
    start elsewhere, so the first frame is not the rest state)."""
    from tissuerl.envs import TissueTask, task_entry

    meta = scripted.demonstration.metadata
    task = TissueTask(task_entry("paper").config)
    rest = meta.extra["rest_layout"]
    np.testing.assert_allclose(rest["tissue"], task.rest_tissue_px, atol=1e-6)
    np.testing.assert_allclose(rest["robot"], task.rest_wrist_px, atol=1e-6)
    assert not np.allclose(meta.layout["robot"], task.rest_wrist_px, atol=1.0)
    task.sim.close()
