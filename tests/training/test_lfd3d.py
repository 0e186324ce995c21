"""Learning check (issue 16): LfD from three stereo demonstration videos on the 3-D task.

Three demonstrations by the model-free servo (seeds 6000-6002), recorded as stereo videos
(both views in one lossless file, the sidecar naming the calibration) and tracked back into
millimetres; the camera frame's model (3 x 32, its input scales floored at 3 mm and 1 mm)
pretrained on them for LfD's 3,000 steps, then Gaussian CEM (continuous moves up to the
schedule's 1.5 mm) learning online on ten targets no tuning used (seeds 420-429). Issue 16's
bar: 8 of 10 within 150 actions.
"""

from __future__ import annotations

import copy

import pytest
import torch

import tissuerl
from tissuerl.demos import load_stereo_demonstrations, record_stereo_demos
from tissuerl.planners import GaussianCEM
from tissuerl.training import Learner, LfDConfig, control
from tissuerl.training.builders import make_learner_parts

pytestmark = pytest.mark.slow

#: Targets of ten that must be reached: the bar. Measured 10 (best errors 1.9-3.65 mm² against
#: the 4 mm² threshold). The same MPC over an untrained model reaches 1 of these 10: the
#: check fails without the demonstrations.
REACHED = 8


def test_lfd_from_three_stereo_videos_reaches_eight_of_ten_3d_targets(tmp_path):
    torch.manual_seed(0)
    recordings = record_stereo_demos("tissue3d", (6000, 6001, 6002), tmp_path / "demos")
    env = tissuerl.make("tissue3d", seed=0)
    model, buffers = make_learner_parts(4, 2, seed=0, capacity=10_000, frame=env.frame)
    paths = [r.demonstration.path for r in recordings]
    loaded = load_stereo_demonstrations(paths, buffer=buffers, progress=False, verbose=False)
    assert loaded.kept > 60 and len(buffers.demos) == loaded.kept
    learner = Learner(model, buffers)
    learner.pretrain(LfDConfig().pretrain_steps)
    reached, finals = 0, []
    for k in range(10):
        episode = copy.deepcopy(learner)  # every target starts from the pretrained model
        planner = GaussianCEM(
            episode.model,
            num_candidates=1000,
            horizon=5,
            max_step_px=max(env.task_spec.step_schedule.steps_px),
            workspace_px=env.workspace_px,
            seed=k,
        )
        env.set_seed(420 + k)
        result = control(env, planner, max_actions=150, learner=episode)
        reached += bool(result.success.all())
        finals.append(round(float(result.errors.min()), 2))
    env.close()
    print(f"LfD (3 stereo videos) {reached}/10 within 150 actions; best errors {finals} mm²")
    assert reached >= REACHED, (reached, finals)
