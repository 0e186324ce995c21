"""The 3-D task over the stereo camera: keys in millimetres, per-view pixels, lift targets,
workspace boxes, and stereo vision against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import tissuerl
from tissuerl.envs.stereo_env import StereoTissueEnv
from tissuerl.models import TissueDynamics
from tissuerl.planners import RandomShooting
from tissuerl.vision import triangulate


def _random_rollout(env, steps: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    bound = env.task_spec.max_step_px

    def policy(td):
        td["action"] = (torch.rand(env.num_arms, 3, generator=gen) * 2 - 1) * bound
        return td

    return env.rollout(steps, policy, break_when_any_done=False)


def test_positions_are_camera_millimetres_and_both_views_agree():
    env = tissuerl.make("tissue3d", seed=0)
    obs = env.reset()
    assert env.frame.unit == "mm" and obs["tissue_mm"].shape == (4, 3)
    sim = env.tasks[0].sim
    np.testing.assert_allclose(obs["tissue_px_right"], sim.tissue_px("right"), atol=1e-4)
    # the calibration a sidecar would name reproduces the positions from the two views
    cal = env.stereo_calibration()
    again = triangulate(cal, obs["tissue_px_left"].double(), obs["tissue_px_right"].double())
    np.testing.assert_allclose(again, obs["tissue_mm"], atol=1e-3)
    assert cal.baseline_mm == pytest.approx(8.0)
    assert 90 < float(obs["tissue_mm"][:, 2].mean()) < 130  # about 120 mm below the camera
    env.close()


def test_lift_targets_need_lifting_and_plain_ones_mostly_do_not():
    """The lift variant's targets raise the markers beside the grasps (towards the camera,
    -z) by more than 1.5 mm; the plain task's are drawn from boxes mostly at the sheet's
    height."""
    lifted = {}
    for name in ("tissue3d", "tissue3d-lift"):
        env = tissuerl.make(name, seed=0)
        rest = env.tasks[0].rest_tissue_mm
        rise = [rest[:3, 2] - env.sample_target(seed).numpy()[:3, 2] for seed in range(6)]
        lifted[name] = np.mean([r.max() > 1.5 for r in rise])
        env.close()
    assert lifted["tissue3d-lift"] == 1.0 and lifted["tissue3d"] < 1.0


def test_a_lift_past_the_box_is_clipped_and_reported():
    env = StereoTissueEnv(seed=0)
    td = env.reset()
    top = float(env.workspace_px[0, 0, 2])  # the box's nearest z: rest - lift_mm
    for _ in range(8):  # 16 mm up against a 12 mm lift
        td["action"] = torch.tensor([[0.0, 0.0, -2.0], [0.0, 0.0, 0.0]])
        td = env.step(td)["next"]
    assert td["clipped"].tolist() == [True, False]
    assert float(td["robot_mm"][0, 2]) == pytest.approx(top, abs=0.05)
    env.close()


def test_stereo_vision_tracks_the_truth_and_the_error_stays_the_truths():
    env = StereoTissueEnv(obs_source="vision", seed=3)
    td = _random_rollout(env, 12, seed=3)
    truth = env.true_tissue_mm()
    tracked = td["next", "tissue_mm"][-1].numpy()
    err = np.linalg.norm(tracked - truth, axis=-1)
    assert err.mean() < 0.5 and err.max() < 1.0, err
    assert td["next", "tracking_ok"].all() and td["next", "robot_found"].all()
    judged = ((torch.as_tensor(truth) - td["target_mm"][-1]) ** 2).sum()
    assert float(td["next", "error_mm2"][-1]) == pytest.approx(float(judged), rel=1e-4)
    env.close()


def test_a_millimetre_planner_needs_a_millimetre_step():
    env = tissuerl.make("tissue3d", seed=0)
    model = TissueDynamics(4, 2, seed=0, frame=env.frame)
    with pytest.raises(ValueError, match="pass step_px in mm"):
        RandomShooting(model, workspace_px=env.workspace_px)
    planner = RandomShooting(model, num_candidates=200, step_px=env.task_spec.step_schedule, seed=0)
    action = planner(env.reset())["action"]
    assert action.shape == (2, 3) and float(action.abs().max()) <= 1.5  # the largest step
    env.close()
