"""The camera frame through the whole method: keys, moves, planners, models, buffers, loops.

A 3-D kinematic toy (:class:`KinematicEnv` with ``frame=CAMERA``) stands in for the stereo
task here, so each piece is checked on the contract itself in seconds.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tissuerl.data import MixedReplayBuffer, make_buffer, transition_keys
from tissuerl.envs import KinematicEnv
from tissuerl.envs.kinematic import KinematicConfig
from tissuerl.frames import CAMERA, IMAGE, Frame, frame_named
from tissuerl.models import TissueDynamics
from tissuerl.planners import CEM, GaussianCEM, JacobianServo, RandomShooting, StepSchedule
from tissuerl.planners.rollout import CandidateRollout
from tissuerl.training import EpsilonGreedy, Learner, MBRLConfig, control, run_mbrl

TOY = KinematicConfig(
    frame=CAMERA,
    home_px=((-10.0, 0.0, 100.0), (10.0, 0.0, 100.0)),
    tissue_rest_px=((-8.0, -10.0, 100.0), (8.0, -10.0, 100.0), (-8.0, 10.0, 98.0), (8, 10, 98)),
    workspace_half_px=8.0,
    max_step_px=2.0,
    success_px2=2.0,
)
SCHEDULE = StepSchedule(thresholds_px2=(6.0, 3.0), steps_px=(1.0, 0.5, 0.25))


def test_frames_name_their_keys_and_moves():
    assert (CAMERA.tissue_key, CAMERA.error_key, CAMERA.residual_key) == (
        "tissue_mm",
        "error_mm2",
        "servo_residual_mm",
    )
    assert IMAGE.target_key == "target_px" and frame_named("camera") is CAMERA
    table = CAMERA.move_table()
    assert table.shape == (7, 3) and torch.equal(table[:5, :2], IMAGE.move_table())
    assert CAMERA.move_names[5:] == ("lift", "lower") and table[5, 2] == -1.0
    with pytest.raises(ValueError, match="unknown frame"):
        frame_named("stereo")
    with pytest.raises(ValueError, match="move 0 must be 'stop'"):
        Frame("bad", "mm", 1, ("up", "stop"), ((1.0,), (0.0,)))
    with pytest.raises(ValueError, match="one 2-vector per move"):
        Frame("bad", "mm", 2, ("stop",), ((0.0,),))


def test_the_camera_toy_keeps_the_contract():
    env = KinematicEnv(TOY, seed=0)
    check_env_specs(env)
    obs = env.reset()
    assert obs["tissue_mm"].shape == (4, 3) and obs["robot_mm"].shape == (2, 3)
    assert "tissue_px" not in obs.keys()  # noqa: SIM118 - a TensorDict
    out = env.step(obs.set("action", torch.tensor([[0.0, 0.0, -5.0], [0.0, 0.0, 0.0]])))
    # the bound (2 mm) clips the lift, and the contract reports it
    assert out["next", "clipped"].tolist() == [True, False]
    assert out["next", "robot_mm"][0, 2] == pytest.approx(98.0)
    with pytest.raises(ValueError, match="need 3 coordinates"):
        KinematicConfig(frame=CAMERA)
    with pytest.raises(ValueError, match="image frame only"):
        KinematicEnv(TOY, from_pixels=True)


def test_random_shooting_draws_the_seven_moves_uniformly():
    model = TissueDynamics(4, 2, seed=0, frame=CAMERA)
    planner = RandomShooting(model, num_candidates=20_000, horizon=3, step_px=1.0, seed=0)
    assert planner.frame is CAMERA and planner.in_keys[0] == "tissue_mm"
    moves = planner._sample_moves((2, 3, 1, 20_000))
    counts = torch.bincount((moves + 3).long().flatten(), minlength=7).float()
    assert counts.numel() == 7
    share = counts / counts.sum()
    assert torch.all((share - 1 / 7).abs() < 0.01), share


@pytest.mark.parametrize("planner_cls", [RandomShooting, CEM, GaussianCEM])
def test_sampling_planners_plan_three_dimensional_moves(planner_cls):
    model = TissueDynamics(4, 2, seed=0, frame=CAMERA)
    env = KinematicEnv(TOY, seed=1)
    kwargs = {} if planner_cls is GaussianCEM else {"step_px": SCHEDULE}
    planner = planner_cls(model, num_candidates=500, horizon=3, seed=0, **kwargs)
    action = planner(env.reset())["action"]
    assert action.shape == (2, 3)
    assert planner.last_plan.shape == (3, 2, 3)


def test_the_fast_rollout_equals_the_plain_one_in_three_dimensions():
    torch.manual_seed(0)
    model = TissueDynamics(4, 2, seed=3, frame=CAMERA)
    feats = torch.randn(64, model.in_features) * 5 + 50
    model.fit_normalization(feats, torch.randn(64, model.out_features))

    class Plain(torch.nn.Module):  # the same model without the fast path's fused layers
        def velocity(self, *args):
            return model.velocity(*args)

    ws = torch.tensor([[[-12.0, -4.0, 95.0], [-4.0, 4.0, 104.0]]] * 2)
    ws[1] += torch.tensor([16.0, 0.0, 0.0])
    tissue = torch.randn(2, 4, 3) + 100
    robot = torch.tensor([[[-8.0, 0.0, 100.0], [8.0, 0.0, 100.0]]]).expand(2, 2, 3)
    target = tissue + 2.0
    disp = torch.randn(6, 4, 2, 50) * 3
    fast = CandidateRollout(model, workspace_px=ws).prefix_costs(tissue, robot, target, disp)
    plain = CandidateRollout(Plain(), workspace_px=ws).prefix_costs(tissue, robot, target, disp)
    torch.testing.assert_close(fast.clone(), plain, rtol=1e-4, atol=1e-3)


def test_exploration_and_buffers_speak_the_camera_frame(tmp_path):
    explorer = EpsilonGreedy(2, step_px=1.5, seed=0, frame=CAMERA)
    actions = explorer.random_action(2000)
    assert actions.shape == (2000, 2, 3)
    assert (actions[..., 2] == -1.5).any() and (actions[..., 2] == 1.5).any()
    env = KinematicEnv(TOY, seed=0)
    obs = env.reset()
    out = env.step(obs.set("action", actions[0]))
    buffers = MixedReplayBuffer(make_buffer(10, seed=0), make_buffer(10, seed=1), frame=CAMERA)
    buffers.extend(out)
    assert set(buffers.sample(4).keys(include_nested=True, leaves_only=True)) == set(
        transition_keys(CAMERA)
    )
    loaded = MixedReplayBuffer.load(buffers.save(tmp_path / "rb"), capacity=10, seed=0)
    assert loaded.frame is CAMERA and len(loaded) == 1
    with pytest.raises(KeyError, match="tissue_px"):
        MixedReplayBuffer(seed=0).extend(out)  # an image-frame buffer refuses camera data


def test_the_jacobian_servo_reaches_a_three_dimensional_target():
    env = KinematicEnv(TOY, seed=4)
    servo = JacobianServo(
        probe_px=0.5, max_step_px=1.0, workspace_px=env.workspace_px, frame=CAMERA
    )
    result = control(env, servo, max_actions=80)
    assert servo.jacobian.shape == (1, 12, 6)
    assert bool(result.success.all()), result.errors[-1]


def test_model_based_rl_learns_the_camera_toy():
    """300 explored actions with seven moves per arm, then MPC on five new targets: the
    learned model reaches at least four (the untrained one, below, reaches none)."""
    env = KinematicEnv(TOY, seed=0)
    model = TissueDynamics(4, 2, seed=0, frame=CAMERA)
    buffers = MixedReplayBuffer(make_buffer(1000, seed=1), make_buffer(1000, seed=2), frame=CAMERA)
    planner = RandomShooting(
        model,
        num_candidates=2000,
        horizon=4,
        step_px=SCHEDULE,
        workspace_px=env.workspace_px,
        seed=0,
    )

    def reached() -> int:
        hits = 0
        for k in range(5):
            env.set_seed(100 + k)
            hits += bool(control(env, planner, max_actions=40).success.all())
        return hits

    untrained = reached()
    explorer = EpsilonGreedy(2, budget=300, step_px=1.0, seed=0, frame=CAMERA)
    config = MBRLConfig(exploration_actions=300, episode_length=50, explore_step_px=1.0, warmup=50)
    run_mbrl(env, Learner(model, buffers), explorer, planner, config)
    assert reached() >= 4 and untrained <= 1


def test_an_image_frame_model_refuses_camera_observations():
    model = TissueDynamics(4, 2, seed=0)
    td = TensorDict(
        tissue_mm=torch.zeros(4, 3), robot_mm=torch.zeros(2, 3), action=torch.zeros(2, 3)
    )
    with pytest.raises(KeyError, match="tissue_px"):
        model(td)


def test_a_copied_model_keeps_the_fast_image_planner():
    """A learner deep-copied per episode (LfD, the bench) keeps its frame's identity, so the
    planner over the copy draws the very plans of the planner over the original."""
    import copy
    import pickle

    assert copy.deepcopy(IMAGE) is IMAGE and pickle.loads(pickle.dumps(CAMERA)) is CAMERA
    model = TissueDynamics(4, 2, seed=0)
    env = KinematicEnv(seed=0)
    obs = env.reset()
    plans = []
    for m in (model, copy.deepcopy(model)):
        planner = RandomShooting(m, num_candidates=500, horizon=3, seed=0)
        assert planner.frame is IMAGE
        planner(obs.clone())
        plans.append(planner.last_moves)
    assert torch.equal(*plans)
