"""Learning check (issue 16): LfD from three stereo demonstration videos on the 3-D task.

Three demonstrations by the model-free servo (seeds 6000-6002), recorded as stereo videos
(both views in one lossless file, the sidecar naming the calibration) and tracked back into
millimetres; the camera frame's model pretrained on them, then MPC learning online: at least
8 of 10 targets (the tests' seeds from 400) reach the task's 4 mm² within 150 actions. The
Jacobian servo on the same targets is printed beside it.
"""

from __future__ import annotations

import copy

import pytest
import torch

import tissuerl
from tissuerl.demos import load_stereo_demonstrations, record_stereo_demos
from tissuerl.planners import JacobianServo, RandomShooting
from tissuerl.training import Learner, control
from tissuerl.training.builders import make_learner_parts

pytestmark = pytest.mark.slow


def servo(env) -> JacobianServo:
    return JacobianServo(
        probe_px=0.5, max_step_px=1.0, workspace_px=env.workspace_px, frame=env.frame
    )


def test_lfd_from_three_stereo_videos_reaches_eight_of_ten_3d_targets(tmp_path):
    torch.manual_seed(0)
    recordings = record_stereo_demos("tissue3d", (6000, 6001, 6002), tmp_path / "demos")
    env = tissuerl.make("tissue3d", seed=0)
    model, buffers = make_learner_parts(4, 2, seed=0, capacity=10_000, frame=env.frame)
    paths = [r.demonstration.path for r in recordings]
    loaded = load_stereo_demonstrations(paths, buffer=buffers, progress=False, verbose=False)
    assert loaded.kept > 60 and len(buffers.demos) == loaded.kept
    learner = Learner(model, buffers)
    learner.pretrain(1000)
    reached, servo_reached = 0, 0
    for k in range(10):
        episode = copy.deepcopy(learner)  # every target starts from the pretrained model
        planner = RandomShooting(
            episode.model,
            num_candidates=3000,
            horizon=5,
            step_px=env.task_spec.step_schedule,
            workspace_px=env.workspace_px,
            seed=k,
        )
        env.set_seed(400 + k)
        reached += bool(control(env, planner, max_actions=150, learner=episode).success.all())
        env.set_seed(400 + k)
        servo_reached += bool(control(env, servo(env), max_actions=150).success.all())
    print(f"LfD (3 demos) {reached}/10, Jacobian servo {servo_reached}/10 within 150 actions")
    assert reached >= 8
    env.close()
