"""Physical variants of the tissue scene: each one changes what it claims, the default nothing.

Every test here fails if its feature is removed (or, for the default, if the default changes).
"""

from __future__ import annotations

import hashlib
from importlib.metadata import version

import mujoco
import numpy as np
import pytest
import torch

from tissuerl.envs import SceneConfig, TissueConfig, TissueEnv, TissueSim, TissueTask
from tissuerl.envs.sim import scene_xml
from tissuerl.vision import MarkerTracker, TrackerConfig

# Recorded from the unmodified code at commit cc63d8b (mujoco 4.1.0, dm_control 1.0.53):
# TissueEnv(seed=0), reset, then the 20 actions of _actions(); the final tissue_px.
_CC63D8B_TISSUE_PX = np.array(
    [
        [179.3324628521179, 173.87954943738094],
        [458.5858897918446, 171.28691565754946],
        [313.67285959276796, 209.32874565858782],
        [320.46441564269225, 382.79152501261484],
    ]
)
_CC63D8B_XML_SHA256 = "97b1e4732156f6d6da120216c61aeb9a937424f3961e7bb508917f2b832896bd"

STIFFENING = ((0.03, 1.0), (0.08, 3.0))


def _actions() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return (torch.rand(20, 2, 2, generator=g) * 2 - 1) * 10.0


def _green_mask(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (g > 120) & (r < 100) & (b < 100)


def _track(sim: TissueSim, image: np.ndarray):
    """One tracker frame, labelled against the exact projections."""
    tracker = MarkerTracker(TrackerConfig.for_counts(len(sim.scene.tissue_uv), 2))
    tracker.reset(expected={"tissue": sim.tissue_px(), "robot": sim.wrist_px()})
    return tracker.track(image)


# -- the default is today's scene -------------------------------------------------------------
def test_default_rollout_matches_cc63d8b():
    env = TissueEnv(seed=0)
    td = env.reset()
    for a in _actions():
        td["action"] = a
        td = env.step(td)["next"]
    np.testing.assert_allclose(env.tasks[0].sim.tissue_px(), _CC63D8B_TISSUE_PX, atol=1e-9, rtol=0)
    env.close()


@pytest.mark.skipif(
    (mujoco.__version__, version("dm_control")) != ("4.1.0", "1.0.53"),
    reason="the recorded MJCF text is that of mujoco 4.1.0 / dm_control 1.0.53",
)
def test_default_model_text_matches_cc63d8b():
    """Same MJCF text, hence the same compiled model, physics and images. If you change the
    default scene on purpose, record the new hash here."""
    xml = scene_xml(SceneConfig())
    assert hashlib.sha256(xml.encode()).hexdigest() == _CC63D8B_XML_SHA256


def test_default_model_has_no_variant_elements():
    m = TissueSim(SceneConfig()).model
    names = [m.tendon(i).name for i in range(m.ntendon)]
    assert not [n for n in names if "_t" in n]
    assert not np.any(m.dof_frictionloss)
    assert not [m.geom(i).name for i in range(m.ngeom) if m.geom(i).name.startswith("instrument")]
    np.testing.assert_array_equal(m.cam_pos[m.camera("top").id], [0, 0, 0.3])


# -- 1. strain-stiffening springs -------------------------------------------------------------
def _response(scene: SceneConfig, offsets_px=(0, 10, 30, 40)) -> np.ndarray:
    """Total marker displacement (px, summed over markers) with arm 0 held at each offset."""
    task = TissueTask(TissueConfig(scene=scene))
    out = []
    for d in offsets_px:
        wrist = task.rest_wrist_px.copy()
        wrist[0, 0] -= d
        px = task.settled_tissue(wrist)
        out.append(np.linalg.norm(px - task.rest_tissue_px, axis=1).sum())
    return np.asarray(out)


def test_stiffening_makes_the_response_nonlinear():
    """Marker displacement per pixel of wrist travel, between 30 and 40 px against 0 to 10 px:
    about the same for linear springs, clearly lower once the tiers engage."""
    lin = _response(SceneConfig())
    stiff = _response(SceneConfig(stiffening=STIFFENING))
    gain_ratio_lin = (lin[3] - lin[2]) / (lin[1] - lin[0])
    gain_ratio_stiff = (stiff[3] - stiff[2]) / (stiff[1] - stiff[0])
    assert gain_ratio_lin > 0.95
    assert gain_ratio_stiff < 0.85
    # Small strains stay below every tier: the first 10 px respond as without stiffening.
    assert abs(stiff[1] - lin[1]) < 0.03 * lin[1]


def test_stiffening_tiers_are_deadband_springs_that_follow_set_params():
    scene = SceneConfig(stiffening=STIFFENING)
    sim = TissueSim(scene)
    m = sim.model
    tiers = {k: [] for k in range(len(STIFFENING))}
    for i in range(m.ntendon):
        name = m.tendon(i).name
        if "_t" in name:
            tiers[int(name.rsplit("_t", 1)[1])].append(i)
    rest = sim.data.ten_length
    for k, (strain, factor) in enumerate(STIFFENING):
        ids = np.asarray(tiers[k])
        assert len(ids) > 500
        np.testing.assert_allclose(m.tendon_stiffness[ids], factor * scene.stiffness)
        np.testing.assert_allclose(m.tendon_lengthspring[ids, 0], rest[ids] * (1 - strain))
        np.testing.assert_allclose(m.tendon_lengthspring[ids, 1], rest[ids] * (1 + strain))
    grip = np.array([m.tendon(i).name.startswith("grip") for i in range(m.ntendon)])
    grip_before = m.tendon_stiffness[grip].copy()
    sim.set_params(stiffness=25.0)
    np.testing.assert_allclose(m.tendon_stiffness[np.asarray(tiers[1])], 3.0 * 25.0)
    np.testing.assert_allclose(m.tendon_stiffness[m.tendon("s1_1_2_1").id], 25.0)
    np.testing.assert_array_equal(m.tendon_stiffness[grip], grip_before)
    # At rest every tier lies inside its dead band: no force, the sheet stays at rest.
    mujoco.mj_forward(m, sim.data)
    assert np.abs(sim.data.qfrc_passive).max() < 1e-9


# -- 2. dry friction with the surface ---------------------------------------------------------
def _settled(task: TissueTask, *offsets_px: float) -> np.ndarray:
    """Tissue pixels after settling with arm 0 at each x offset in turn, from rest."""
    task.sim.reset()
    for d in offsets_px:
        wrist = task.rest_wrist_px.copy()
        wrist[0, 0] -= d
        task.settle_at(wrist)
    return task.sim.tissue_px()


def test_friction_holds_the_sheet_against_small_moves():
    free = TissueTask(TissueConfig())
    rough = TissueTask(TissueConfig(scene=SceneConfig(friction_n=0.004)))
    m = rough.sim.model
    assert np.all(m.dof_frictionloss == 0.004) and m.nv == 2 * 11 * 11
    moved_free = np.abs(_settled(free, 1.0) - free.rest_tissue_px).max()
    moved_rough = np.abs(_settled(rough, 1.0) - rough.rest_tissue_px).max()
    assert moved_free > 0.2  # px
    assert moved_rough < 0.05 * moved_free


def test_friction_makes_the_response_depend_on_the_path():
    """The same wrist placement, reached directly or after overshooting, settles the markers
    at the same place without friction and at different places with it."""
    for friction, differs in ((0.0, False), (0.004, True)):
        task = TissueTask(TissueConfig(scene=SceneConfig(friction_n=friction)))
        direct = _settled(task, 10.0)
        overshoot = _settled(task, 30.0, 10.0)
        gap = np.abs(direct - overshoot).max()
        assert (gap > 1.0) if differs else (gap < 1e-3), (friction, gap)


# -- 3. a stiff inclusion ---------------------------------------------------------------------
def _inclusion_task(**kwargs) -> TissueTask:
    cfg = TissueConfig(
        scene=SceneConfig(stiffening=((0.1, 2.0),)),
        inclusion_radius_frac=0.1,
        inclusion_stiffness_factor=4.0,
        **kwargs,
    )
    return TissueTask(cfg)


def test_inclusion_stiffens_the_springs_in_its_disc_only():
    task = _inclusion_task(stiffness_range=(8.0, 12.0))
    sim, scene = task.sim, task.config.scene
    m = sim.model
    grip = np.array([m.tendon(i).name.startswith("grip") for i in range(m.ntendon)])
    grip_before = m.tendon_stiffness[grip].copy()
    factor = np.array([2.0 if "_t" in m.tendon(i).name else 1.0 for i in sim.spring_tendons])
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        task.initialize_episode(rng)
        stiffness = np.random.default_rng(seed).uniform(8.0, 12.0)  # the episode's own draw
        centre = np.asarray(scene.uv_to_xy(task.inclusion_uv))
        dist = np.linalg.norm(sim.spring_midpoints_xy() - centre, axis=1)
        inside = dist <= 0.1 * scene.size_m[0]
        assert 20 < inside.sum() < 0.5 * len(inside)
        k = m.tendon_stiffness[sim.spring_tendons]
        np.testing.assert_allclose(k[inside], 4.0 * stiffness * factor[inside])
        np.testing.assert_allclose(k[~inside], stiffness * factor[~inside])
        np.testing.assert_array_equal(m.tendon_stiffness[grip], grip_before)


def test_inclusion_centre_varies_with_the_seed():
    task = _inclusion_task()
    centres = []
    for seed in (0, 0, 1, 2):
        task.initialize_episode(np.random.default_rng(seed))
        centres.append(task.inclusion_uv)
    assert centres[0] == centres[1]
    assert len(set(centres[1:])) == 3
    nx = task.config.scene.nodes[0]
    for u, v in centres:
        assert 1 / (nx - 1) <= u <= 1 - 1 / (nx - 1) and 1 / (nx - 1) <= v <= 1 - 1 / (nx - 1)


@pytest.mark.parametrize("stiffness_range", [None, (8.0, 12.0)])
def test_no_inclusion_draws_no_extra_random_numbers(stiffness_range):
    task = TissueTask(TissueConfig(stiffness_range=stiffness_range))
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    task.initialize_episode(rng)
    if stiffness_range is not None:
        ref.uniform(*stiffness_range)
    assert rng.random() == ref.random()
    assert task.inclusion_uv is None
    m = task.sim.model
    springs = task.sim.spring_tendons
    assert len(np.unique(m.tendon_stiffness[springs])) == 1


# -- 4. camera pose ---------------------------------------------------------------------------
def test_camera_yaw_rotates_the_marker_layout():
    straight = TissueSim(SceneConfig())
    turned = TissueSim(SceneConfig(camera_yaw_deg=90.0))
    c = np.asarray(straight.camera.centre_px)
    du, dv = (straight.tissue_px() - c).T
    # The camera turns counter-clockwise seen from above: the scene turns clockwise in the image.
    np.testing.assert_allclose(turned.tissue_px() - c, np.stack([-dv, du], axis=1), atol=1e-6)
    assert np.abs(du).max() > 50 and np.abs(dv).max() > 50


def test_camera_shift_moves_the_projections():
    base = TissueSim(SceneConfig())
    shifted = TissueSim(SceneConfig(camera_xy_m=(0.01, -0.005)))
    depth = base.camera.position[2] - base.tissue_xyz()[:, 2]
    expected = base.tissue_px() + base.camera.focal_px * np.stack(
        [-0.01 / depth, -0.005 / depth], axis=1
    )
    np.testing.assert_allclose(shifted.tissue_px(), expected, atol=1e-6)


@pytest.mark.parametrize("fast", [False, True], ids=["full", "fast"])
def test_rendered_markers_follow_the_camera_pose(fast):
    sim = TissueSim(SceneConfig(camera_yaw_deg=90.0, camera_xy_m=(0.005, -0.004)))
    result = _track(sim, sim.render(fast=fast))
    assert result.found["tissue"].all() and result.found["robot"].all()
    np.testing.assert_allclose(result.measured["tissue"], sim.tissue_px(), atol=0.5)
    np.testing.assert_allclose(result.measured["robot"], sim.wrist_px(), atol=0.5)
    sim.close()


# -- 5. instrument shafts ---------------------------------------------------------------------
def _cover_marker0(sim: TissueSim) -> None:
    """Put gripper 0 (its shaft runs to the left) 15 mm right of marker 0, tissue at rest."""
    m0 = sim.tissue_xyz()[0]
    sim.data.mocap_pos[sim.model.body("gripper0").mocapid[0]] = (m0[0] + 0.015, m0[1], 0.0)
    mujoco.mj_kinematics(sim.model, sim.data)


@pytest.mark.parametrize("fast", [False, True], ids=["full", "fast"])
def test_shaft_hides_the_marker_under_it(fast):
    for shafts in (False, True):
        sim = TissueSim(SceneConfig(instrument_shafts=shafts))
        _cover_marker0(sim)
        image = sim.render(fast=fast)
        u, v = sim.tissue_px()[0]
        rows, cols = np.mgrid[: image.shape[0], : image.shape[1]]
        near = (cols - u) ** 2 + (rows - v) ** 2 < 12**2
        green_near = int((_green_mask(image) & near).sum())
        found = _track(sim, image).found
        if shafts:
            assert green_near == 0
            assert found["tissue"].tolist() == [False, True, True, True]
        else:
            assert green_near > 50
            assert found["tissue"].all()
        assert found["robot"].all()
        sim.close()


@pytest.mark.parametrize("fast", [False, True], ids=["full", "fast"])
def test_wrist_discs_stay_on_top_of_the_shafts(fast):
    sim = TissueSim(SceneConfig(instrument_shafts=True))
    m = sim.model
    assert m.geom("instrument0").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert m.geom("instrument0").size[0] == pytest.approx(0.004)
    result = _track(sim, sim.render(fast=fast))
    assert result.found["robot"].all() and result.found["tissue"].all()
    # A disc partly covered by its shaft would pull the blob centroid off the projection.
    np.testing.assert_allclose(result.measured["robot"], sim.wrist_px(), atol=0.5)
    sim.close()


def test_vision_env_runs_with_shafts():
    cfg = TissueConfig(scene=SceneConfig(instrument_shafts=True))
    env = TissueEnv(cfg, obs_source="vision", seed=0)
    td = env.reset()
    assert td["tissue_found"].all() and td["robot_found"].all()
    env.close()


# -- 6. two-cell (bending) springs and free edges ---------------------------------------------
def test_bend_springs_span_two_cells_and_follow_set_params():
    scene = SceneConfig(stiffness=4.0, bend_stiffness_factor=3.0)
    sim = TissueSim(scene)
    m = sim.model
    bends = [i for i in range(m.ntendon) if m.tendon(i).name.startswith("b")]
    assert bends
    np.testing.assert_allclose(m.tendon_stiffness[bends], 12.0)
    # each spans two lattice cells at rest: the shortest is two rows (2 x 10 mm), the longest
    # a diagonal across two cells each way
    lengths = m.tendon_lengthspring[bends, 0]
    row, col = scene.size_m[1] / 12, scene.size_m[0] / 12
    np.testing.assert_allclose(lengths.min(), 2 * row)
    np.testing.assert_allclose(lengths.max(), 2 * np.hypot(row, col))
    sim.set_params(stiffness=8.0)
    np.testing.assert_allclose(m.tendon_stiffness[bends], 24.0)
    plain = TissueSim(SceneConfig()).model
    assert not [i for i in range(plain.ntendon) if plain.tendon(i).name.startswith("b")]


def test_bend_springs_keep_a_large_workspace_from_folding():
    """The lattice alone folds at a grasp patch's corner when the wrists are dragged far
    (the env raises); two-cell springs keep every element the right way up."""
    from tissuerl.envs import TissueSimulationError

    def drive(scene):
        env = TissueEnv(TissueConfig(workspace_half_px=90, scene=scene), seed=21)
        g = torch.Generator().manual_seed(21)
        td = env.reset()
        for _ in range(150):
            td["action"] = (torch.rand(2, 2, generator=g) * 2 - 1) * 10
            td = env.step(td)["next"]
        return env.tasks[0].sim.min_area_ratio()

    with pytest.raises(TissueSimulationError, match="folded"):
        drive(SceneConfig(stiffness=4.0))
    assert drive(SceneConfig(stiffness=4.0, bend_stiffness_factor=3.0)) > 0.0


def test_free_edges_move_and_fixed_ones_do_not():
    scene = SceneConfig(fixed_edges=("top",))
    sim = TissueSim(scene)
    nx, ny = scene.nodes
    fixed = sim.boundary_mask().reshape(ny, nx)
    assert fixed[0].all() and not fixed[1:].any()
    task = TissueTask(TissueConfig(scene=scene))
    rest = task.sim.node_xy().reshape(ny, nx, 2)
    task.settle_at(task.rest_wrist_px + np.array([[0.0, 40.0], [0.0, 40.0]]))
    moved = np.linalg.norm(task.sim.node_xy().reshape(ny, nx, 2) - rest, axis=-1)
    assert moved[0].max() == 0.0, "the attached edge stays put"
    assert moved[-1].max() > 1e-3, "the free bottom edge follows the pull"
    with pytest.raises(ValueError, match="unknown edges"):
        SceneConfig(fixed_edges=("north",))
