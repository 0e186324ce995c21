"""The 3-D tissue physics and its stereo camera: each test asserts a physical behaviour in
numbers (millimetres, pixels), so removing the feature it names makes it fail."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tissuerl.envs import Scene3DConfig, TissueSim3D, TissueSimulationError, build_scene3d

PERIOD_S = 0.5


@pytest.fixture(scope="module")
def sim():
    sim = TissueSim3D(Scene3DConfig())
    yield sim
    sim.close()


@pytest.fixture
def rest(sim):
    sim.reset()
    return sim


def _node_rest_x(cfg: Scene3DConfig) -> np.ndarray:
    nx, ny = cfg.nodes
    return np.array([cfg.node_rest_xyz(c, r)[0] for r in range(ny) for c in range(nx)])


def _move(sim: TissueSim3D, offset_mm, settle: int = 1) -> np.ndarray:
    residual = sim.move_wrists(sim.wrist_mm() + np.asarray(offset_mm, dtype=float), PERIOD_S)
    sim.settle(settle)
    return residual


# -- the sheet on its support -------------------------------------------------------------------
def test_sheet_rests_on_support_and_overhang_sags(rest):
    cfg = rest.scene
    xyz = rest.node_xyz()
    top, edge = rest.support_top_z, cfg.support_box[1][0]
    rest_x = _node_rest_x(cfg)
    supported = rest_x < edge - cfg.node_radius_m
    # Every node sphere lies on or above the support's top (contact penetration < 0.1 mm) ...
    np.testing.assert_array_less(top - 1e-4, xyz[supported, 2] - cfg.node_radius_m)
    # ... and the supported ones rest on it, not above it (gravity is on).
    np.testing.assert_allclose(xyz[supported, 2], top + cfg.node_radius_m, atol=3e-4)
    # The overhang sags well below the support's top: the flap hangs over the edge.
    overhang = rest_x > edge
    assert overhang.any()
    assert xyz[overhang, 2].min() < top - 0.010
    assert xyz[overhang, 2].max() < xyz[supported, 2].min()
    # The attached edge stays exactly where it was built.
    fixed = rest.fixed_mask()
    assert fixed.sum() == cfg.nodes[1]
    np.testing.assert_allclose(xyz[fixed, 0], -cfg.size_m[0] / 2, atol=1e-12)


def test_only_nodes_touch_the_support(rest):
    m, d = rest.model, rest.data
    support = m.geom("support").id
    assert d.ncon > 0.5 * np.count_nonzero(~rest.fixed_mask())  # most free nodes lie on it
    for c in d.contact[: d.ncon]:
        other = c.geom2 if c.geom1 == support else c.geom1
        assert support in (c.geom1, c.geom2)
        assert m.geom(other).name.endswith("_g") and m.geom(other).name.startswith("n")


# -- wrist moves -------------------------------------------------------------------------------
def test_lifting_wrists_lifts_markers_and_lowering_returns_them(rest):
    cfg = rest.scene
    mm0, xyz0 = rest.tissue_mm(), rest.tissue_xyz()
    residual = _move(rest, [0.0, 0.0, -10.0])  # camera z is depth: -10 mm is 10 mm up
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    assert not rest.clipped.any()
    rise = mm0[:, 2] - rest.tissue_mm()[:, 2]
    # The markers beside and between the grasps come off the support by millimetres.
    assert np.all(rise[:3] > 1.5), rise
    lifted = rest.tissue_xyz()[:3, 2] - 2 * cfg.node_radius_m - rest.support_top_z  # on top
    assert np.all(lifted > 1.5e-3), lifted
    _move(rest, [0.0, 0.0, 10.0], settle=2)
    np.testing.assert_allclose(rest.tissue_mm(), mm0, atol=0.1)
    np.testing.assert_allclose(rest.tissue_xyz(), xyz0, atol=1e-4)


@pytest.mark.parametrize("axis", [0, 1])
def test_sideways_move_moves_markers_sideways(rest, axis):
    mm0 = rest.tissue_mm()
    offset = np.zeros(3)
    offset[axis] = 10.0
    _move(rest, offset + [0.0, 0.0, -5.0])  # slightly lifted, as a surgeon drags tissue
    shift = rest.tissue_mm() - mm0
    assert np.all(shift[:, axis] > 2.0), shift
    # The wrists went exactly where they were sent.
    assert not rest.clipped.any()


def test_gripper_commanded_into_support_stops_above_it(rest):
    cfg = rest.scene
    w0 = rest.wrist_mm()
    residual = rest.move_wrists(w0 + [0.0, 0.0, 15.0], PERIOD_S)  # 15 mm down, into the organ
    assert rest.clipped.all()
    np.testing.assert_allclose(residual, 15.0, atol=1e-6)  # held at the surface: 15 mm short
    jaws = rest.mocap_pos()
    np.testing.assert_allclose(jaws[:, 2], rest.support_top_z + cfg.node_radius_m, atol=1e-9)
    np.testing.assert_allclose(rest.wrist_mm(), w0, atol=1e-6)
    # The tissue under the jaws is pressed onto the support, not through it.
    assert rest.node_xyz()[:, 2].min() > -0.05  # nothing fell through
    supported = _node_rest_x(cfg) < cfg.support_box[1][0] - cfg.node_radius_m
    assert np.all(rest.node_xyz()[supported, 2] > rest.support_top_z + cfg.node_radius_m - 3e-4)


def test_keep_out_pushes_to_the_nearest_face(rest):
    cfg = rest.scene
    (x0, y0, _), (x1, _, top) = cfg.support_box
    r, j = cfg.node_radius_m, cfg.jaw_radius_m
    points = np.array(
        [
            [0.0, 0.0, top - 0.002],  # under the top, far from the sides: up to the top
            [x1 - 0.001, 0.0, top - 0.010],  # low, just inside the right side: out sideways
            [x1 + j + 0.001, 0.0, top - 0.010],  # beside the support: untouched
            [0.0, 0.0, top + r + 0.001],  # above it: untouched
        ]
    )
    out = rest.keep_out_of_support(points)
    np.testing.assert_allclose(out[0], [0.0, 0.0, top + r])
    np.testing.assert_allclose(out[1], [x1 + j, 0.0, top - 0.010])
    np.testing.assert_array_equal(out[2:], points[2:])
    assert x0 < 0 < x1 and y0 < 0


def test_path_never_enters_support(rest):
    """A straight line from beside the flap to the middle of the support top would cut
    through the support's corner: its substeps are pushed out."""
    cfg = rest.scene
    edge = cfg.support_box[1][0]
    w = rest.wrist_mm()
    beside = rest.to_world(w) - rest.wrist_xyz() + rest.mocap_pos()  # the jaws, world
    beside[:, 0] = edge + cfg.jaw_radius_m + 0.004
    beside[:, 2] = rest.support_top_z - 0.004
    path = rest.gripper_path(rest.keep_out_of_support(beside), 50)
    lo, hi = rest._keep_out
    inside = np.all((path > lo + 1e-9) & (path < hi - 1e-9), axis=-1)
    assert not inside.any()


# -- state -------------------------------------------------------------------------------------
def test_get_set_state_round_trips_exactly(rest):
    _move(rest, [3.0, -2.0, -6.0], settle=0)
    state = rest.get_state()
    mm = rest.tissue_mm()
    _move(rest, [-5.0, 4.0, 2.0])
    first = rest.tissue_mm()
    rest.set_state(state)
    np.testing.assert_array_equal(rest.get_state(), state)
    np.testing.assert_array_equal(rest.tissue_mm(), mm)
    _move(rest, [-5.0, 4.0, 2.0])
    np.testing.assert_array_equal(rest.tissue_mm(), first)  # same state, same future


def test_divergence_raises_and_reset_clears_it():
    sim = TissueSim3D(Scene3DConfig())
    sim.model.tendon_stiffness[:] *= 1e4  # far past the explicit springs' stability limit
    with pytest.raises(TissueSimulationError, match="timestep"):
        _move(sim, [5.0, 0.0, -5.0])
    assert sim.diverged
    sim.model.tendon_stiffness[:] /= 1e4
    sim.reset()
    assert not sim.diverged
    _move(sim, [5.0, 0.0, -5.0])


# -- cameras -----------------------------------------------------------------------------------
def test_camera_frame_agrees_with_world_and_projection(rest):
    _move(rest, [4.0, 3.0, -8.0], settle=0)
    xyz = rest.tissue_xyz()
    mm = rest.tissue_mm()
    np.testing.assert_allclose(mm, rest.to_camera_mm(xyz), atol=1e-12)
    np.testing.assert_allclose(rest.to_world(mm), xyz, atol=1e-12)
    np.testing.assert_allclose(rest.wrist_mm(), rest.to_camera_mm(rest.wrist_xyz()), atol=1e-12)
    # The left camera frame is OpenCV's: K @ X / Z is the exact projection.
    left, right = rest.cameras
    hom = mm @ left.intrinsic_matrix().T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], rest.tissue_px("left"), atol=1e-9)
    np.testing.assert_allclose(mm[:, 2], 1e3 * left.depth(xyz), atol=1e-9)
    # The right view is the left one shifted by the baseline along x (a rectified pair).
    R, t = right.world_to_camera()
    right_mm = 1e3 * (xyz @ R.T + t)
    np.testing.assert_allclose(right_mm - mm, [[-1e3 * rest.scene.stereo_baseline_m, 0, 0]] * 4)


def test_stereo_pair_is_rectified_with_documented_disparity(rest):
    cfg = rest.scene
    left, right = rest.tissue_px("left"), rest.tissue_px("right")
    np.testing.assert_allclose(left[:, 1], right[:, 1], atol=1e-9)  # same rows
    disparity = left[:, 0] - right[:, 0]
    depth_m = rest.tissue_mm()[:, 2] / 1e3
    np.testing.assert_allclose(disparity, cfg.focal_px * cfg.stereo_baseline_m / depth_m)
    # On the support, 0.12 m below the cameras: ~38.8 px, 3.1 mm of depth per pixel.
    assert cfg.disparity_px == pytest.approx(38.8, abs=0.1)
    assert cfg.depth_per_px_m == pytest.approx(3.09e-3, abs=0.01e-3)


def _green_centroids(image: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """Centroid of the green blob nearest each expected pixel, ``[P, 2]``."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    mask = ((g > 120) & (r < 100) & (b < 100)).astype(np.uint8)
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask)
    blobs = centroids[1:][stats[1:, cv2.CC_STAT_AREA] >= 10]
    assert len(blobs) == len(expected), f"{len(blobs)} green blobs, {len(expected)} markers"
    nearest = np.argmin(np.linalg.norm(blobs[None] - expected[:, None], axis=-1), axis=1)
    return blobs[nearest]


@pytest.mark.parametrize(
    "offset_mm, fast",
    [((0.0, 0.0, 0.0), False), ((6.0, -4.0, -10.0), False), ((6.0, -4.0, -10.0), True)],
)
def test_rendered_markers_match_projections(rest, offset_mm, fast):
    if any(offset_mm):
        _move(rest, offset_mm)
    for view, image in zip(("left", "right"), rest.render_pair(fast=fast), strict=True):
        assert image.shape == (rest.scene.image_height, rest.scene.image_width, 3)
        assert image.dtype == np.uint8
        expected = rest.tissue_px(view)
        np.testing.assert_allclose(_green_centroids(image, expected), expected, atol=0.5)


def test_fast_look_hides_only_the_springs(rest):
    full, fast = rest.render("right"), rest.render("right", fast=True)
    changed = np.any(full != fast, axis=-1)
    assert changed.mean() > 0.05  # the springs cover a good part of the sheet's image

    def green(img):
        return (img[..., 1] > 120) & (img[..., 0] < 100) & (img[..., 2] < 100)

    # ... but not the markers: the same green pixels, to a few at the blobs' rims.
    assert np.count_nonzero(green(full) != green(fast)) < 0.05 * np.count_nonzero(green(full))


def test_whole_sheet_and_wrists_stay_in_both_views(rest):
    _move(rest, [0.0, 0.0, -20.0])  # wrists 20 mm up, towards the cameras
    for view in ("left", "right"):
        cam = rest.camera(view)
        px = np.concatenate([cam.project(rest.node_xyz()), rest.wrist_px(view)])
        assert np.all((px > 0) & (px < [cam.width - 1, cam.height - 1]))


# -- configuration -----------------------------------------------------------------------------
def test_model_has_named_stereo_cameras_and_gravity():
    m = TissueSim3D(Scene3DConfig(camera_pitch_deg=10.0)).model
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    for name in ("left", "right"):
        assert m.camera(name).fovy[0] == Scene3DConfig().fovy_deg
    assert m.nv == 3 * (11 * 9 - 9)  # three slide joints per free node


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"stiffness": 0.0}, "stiffness"),
        ({"overhang_m": 0.2}, "overhang_m"),
        ({"fixed_edges": ("side",)}, "fixed_edges"),
        ({"camera_pitch_deg": 60.0}, "camera_pitch_deg"),
        ({"tissue_uv": ((1.5, 0.5),)}, "tissue_uv"),
    ],
)
def test_invalid_config_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Scene3DConfig(**kwargs)


def test_grasp_patch_on_fixed_edge_is_refused():
    with pytest.raises(ValueError, match="grasp point"):
        build_scene3d(Scene3DConfig(grasp_uv=((0.1, 0.5),)))
