"""The simulated task's episode logic (``tissuerl.envs.task``) on the real MuJoCo tissue.

:class:`TissueTask` is used without the env by the demonstrators (scripted, teleoperated,
replayed), so its configuration checks, workspace, command, randomisation and target draw are
checked here directly. Short control periods keep each test well under a second or two.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tissuerl.envs import TissueConfig
from tissuerl.envs.sim import TissueSim, step_period
from tissuerl.envs.task import TissueTask

FAST = {"control_period": 0.1, "target_settle_periods": 1}


@pytest.fixture(scope="module")
def task() -> TissueTask:
    return TissueTask(TissueConfig(**FAST))


def test_a_configuration_is_checked_where_it_is_made() -> None:
    """Each refusal names the field; the edges the docstring allows are accepted."""
    bad = [
        ({"workspace_half_px": 0.0}, r"^TissueConfig.workspace_half_px must be positive, got 0"),
        ({"target_draw": "random"}, r"^TissueConfig.target_draw must be 'settled' or 'per_point'"),
        (
            {"init_wrist_px": 46.0},
            r"^TissueConfig.init_wrist_px must not exceed workspace_half_px$",
        ),
        ({"stiffness_range": (12.0, 8.0)}, r"^TissueConfig.stiffness_range must be \(low, high\)"),
        ({"damping_range": (-0.1, 0.2)}, r"^TissueConfig.damping_range must be \(low, high\)"),
        (
            {"inclusion_stiffness_factor": 0.0},
            r"^TissueConfig needs inclusion_radius_frac >= 0 and",
        ),
        ({"inclusion_radius_frac": -0.1}, r"inclusion_stiffness_factor > 0$"),
    ]
    for changes, match in bad:
        with pytest.raises(ValueError, match=match):
            TissueConfig(**changes)
    for changes in (
        {"workspace_half_px": 0.5, "init_wrist_px": 0.5},  # small, and a start on the border
        {"target_draw": "per_point"},
        {"stiffness_range": (0.0, 0.0), "damping_range": (0.1, 0.1)},
        {"inclusion_radius_frac": 0.0, "inclusion_stiffness_factor": 0.5},
    ):
        TissueConfig(**changes)


def test_clip_to_workspace_clips_both_ways_and_reports_each_arm(task) -> None:
    """A desired wrist beyond either side of its square is put on the border, and only the
    arms that were moved are reported, even by half a pixel."""
    rest, h = task.rest_wrist_px, task.config.workspace_half_px
    want = rest + np.array([[-(h + 0.5), 3.0], [2.0, h + 7.0]])
    clipped, was = task.clip_to_workspace(want)
    np.testing.assert_allclose(clipped, rest + np.array([[-h, 3.0], [2.0, h]]))
    assert was.tolist() == [True, True]
    inside = rest + np.array([[3.0, -4.0], [0.0, 0.0]])
    clipped, was = task.clip_to_workspace(inside)
    np.testing.assert_array_equal(clipped, inside)
    assert was.tolist() == [False, False]
    _, was = task.clip_to_workspace(rest + np.array([[0.0, 0.0], [h + 0.5, 0.0]]))
    assert was.tolist() == [False, True]


def test_a_command_is_bounded_and_its_mocap_puts_the_wrists_there(task) -> None:
    """``command`` bounds the move to ``max_step_px``, reports the arm it cut, and the mocap
    positions it returns drive the wrists exactly to the commanded pixels (the demonstrators
    step the physics with them)."""
    task.sim.reset()
    rest = task.rest_wrist_px
    cmd = task.command(np.array([[20.0, 0.0], [0.0, -4.0]]))
    np.testing.assert_allclose(cmd.wrist_px, rest + np.array([[10.0, 0.0], [0.0, -4.0]]))
    assert cmd.clipped.tolist() == [True, False]
    np.testing.assert_allclose(cmd.mocap, task.sim.wrist_mocap_for_px(cmd.wrist_px))
    step_period([task.sim], [cmd.mocap], task.nsub)
    np.testing.assert_allclose(task.sim.wrist_px(), cmd.wrist_px, atol=1e-6)
    task.sim.reset()


def test_check_valid_names_the_cause_and_lets_a_reset_tissue_go_on(task) -> None:
    """A diverged physics raises once, with what to change; after the tissue is reset the
    next check passes (the flag is cleared, so one bad episode does not end every later one)."""
    from tissuerl.envs.sim import TissueSimulationError

    task.sim.reset()
    task.sim.diverged = True
    diverged = r"^step 3: the physics diverged .*; lower SceneConfig.timestep or the spring stiff"
    with pytest.raises(TissueSimulationError, match=diverged + "nesses$"):
        task.check_valid("step 3")
    task.sim.reset()
    task.check_valid("step 4")
    folded = TissueTask(TissueConfig(min_area_ratio=1.5, **FAST))  # every element "folded"
    folded_msg = r"folded over .*; lower SceneConfig.grip_stiffness or the workspace size$"
    with pytest.raises(TissueSimulationError, match=folded_msg):
        folded.check_valid("step 1")


def test_each_episode_applies_its_drawn_stiffness_damping_and_wrist_start() -> None:
    """Per-episode randomisation reaches the physics: the lattice stiffness and the damping
    are the episode's draws (in that order, from its random state), and the wrists start at
    rest plus the drawn offset, in both directions; an offset range under a pixel still
    moves them."""
    cfg = TissueConfig(
        stiffness_range=(8.0, 12.0), damping_range=(0.05, 0.2), init_wrist_px=20.0, **FAST
    )
    task = TissueTask(cfg)
    springs = task.sim.spring_tendons
    offsets = []
    for seed in range(3):
        task.initialize_episode(np.random.default_rng(seed))
        ref = np.random.default_rng(seed)
        stiffness, damping = ref.uniform(8.0, 12.0), ref.uniform(0.05, 0.2)
        offset = ref.uniform(-20.0, 20.0, size=(2, 2))
        np.testing.assert_allclose(task.sim.model.tendon_stiffness[springs], stiffness)
        np.testing.assert_allclose(task.sim.model.dof_damping, damping)
        np.testing.assert_allclose(task.sim.wrist_px(), task.rest_wrist_px + offset, atol=1e-6)
        offsets.append(offset)
    assert np.min(offsets) < -5.0 and np.max(offsets) > 5.0
    small = TissueTask(TissueConfig(init_wrist_px=0.5, **FAST))
    small.initialize_episode(np.random.default_rng(0))
    moved = np.abs(small.sim.wrist_px() - small.rest_wrist_px)
    assert 0.0 < moved.max() <= 0.5


def test_inclusion_centres_cover_the_interior_and_only_the_interior() -> None:
    """The inclusion's centre is uniform over the free nodes' span (one node in from each
    edge), in both directions: over many episodes the centres reach close to each border of
    that span and never cross it."""
    task = TissueTask(TissueConfig(inclusion_radius_frac=0.1, **FAST))
    nx, ny = task.config.scene.nodes
    centres = []
    for seed in range(2000):
        task.initialize_episode(np.random.default_rng(seed))
        centres.append(task.inclusion_uv)
    u, v = np.array(centres).T
    for c, n in ((u, nx), (v, ny)):
        low, high = 1 / (n - 1), 1 - 1 / (n - 1)
        assert low <= c.min() < low + 0.005 and high - 0.005 < c.max() <= high


def test_grasp_jitter_moves_each_grasp_by_whole_nodes_both_ways() -> None:
    """With ``grasp_jitter_nodes=1`` each grasp point moves by -1, 0 or +1 lattice node along
    each axis, per episode and per arm, and the wrists' rest pixels and workspace squares move
    with it (a workspace left at the old grasp would let the wrists leave their squares). An
    inclusion is placed on the jittered sheet too."""
    base = TissueConfig(**FAST)
    task = TissueTask(dataclasses.replace(base, grasp_jitter_nodes=1, inclusion_radius_frac=0.1))
    nx, ny = base.scene.nodes
    grasp = np.array(base.scene.grasp_uv)
    steps = []
    for seed in (2, 9, 11):  # between them: -1, 0 and +1 on both axes
        task.initialize_episode(np.random.default_rng(seed))
        shift = (np.array(task.sim.scene.grasp_uv) - grasp) * [nx - 1, ny - 1]
        np.testing.assert_allclose(shift, np.round(shift), atol=1e-9)
        steps.append(np.round(shift))
        assert task.inclusion_uv is not None
        fresh = TissueSim(task.sim.scene)
        np.testing.assert_allclose(task.rest_wrist_px, fresh.wrist_px())
        np.testing.assert_allclose(task.rest_tissue_px, fresh.tissue_px())
        np.testing.assert_allclose(task.workspace_px.mean(axis=1), fresh.wrist_px())
        fresh.close()
    steps = np.array(steps)
    for axis in range(2):
        assert set(steps[..., axis].ravel()) == {-1.0, 0.0, 1.0}


def test_settle_at_settles_the_given_sim_for_the_configured_periods(task) -> None:
    """``settle_at`` drives for one period and holds for ``target_settle_periods`` more, on the
    simulator it is given (the floor search settles scratch copies, never the episode's)."""
    scratch = TissueSim(task.config.scene)
    task.sim.reset()
    wrist = task.rest_wrist_px + np.array([[12.0, -5.0], [0.0, 8.0]])
    task.settle_at(wrist, sim=scratch)
    np.testing.assert_allclose(scratch.wrist_px(), wrist, atol=1e-6)
    np.testing.assert_allclose(task.sim.wrist_px(), task.rest_wrist_px)  # untouched
    periods = 1 + task.config.target_settle_periods
    assert scratch.data.time == pytest.approx(periods * task.nsub * scratch.model.opt.timestep)
    scratch.close()


def test_sample_target_is_the_settled_tissue_of_a_uniform_wrist_draw(task) -> None:
    """The task's target draw is the env's: wrists uniform in their squares, then where the
    tissue settles; a seed gives the same target, another seed another one."""
    ws = task.workspace_px
    first = task.sample_target(np.random.default_rng(4))
    wrist = np.random.default_rng(4).uniform(ws[:, 0], ws[:, 1])
    np.testing.assert_allclose(first, task.settled_tissue(wrist))
    np.testing.assert_allclose(first, task.sample_target(np.random.default_rng(4)))
    other = task.sample_target(np.random.default_rng(5))
    assert np.abs(other - first).max() > 1.0
    assert np.abs(first - task.rest_tissue_px).max() > 1.0
