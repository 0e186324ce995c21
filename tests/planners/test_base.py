from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.planners import Planner


class Greedy(Planner):
    """A user's planner: one method. Moves each wrist toward the mean tissue error."""

    def plan(self, tissue_px, robot_px, target_px):
        pull = (target_px - tissue_px).mean(-2, keepdim=True)
        return pull.expand_as(robot_px).clamp(-3.0, 3.0)


def test_one_method_planner_handles_any_batch_shape():
    planner = Greedy()
    td = TensorDict(
        tissue_px=torch.zeros(4, 2), robot_px=torch.zeros(2, 2), target_px=torch.ones(4, 2) * 10
    )
    torch.testing.assert_close(planner(td)["action"], torch.full((2, 2), 3.0))
    batched = td.expand(3, 5).clone()
    assert planner(batched)["action"].shape == (3, 5, 2, 2)


def test_base_plan_is_abstract():
    td = TensorDict(
        tissue_px=torch.zeros(4, 2), robot_px=torch.zeros(2, 2), target_px=torch.zeros(4, 2)
    )
    with pytest.raises(NotImplementedError):
        Planner()(td)


def test_custom_planner_drives_tissue_env():
    envs = pytest.importorskip("tissuerl.envs")
    env = envs.TissueEnv(seed=0)
    rollout = env.rollout(4, policy=Greedy())
    assert rollout["action"].shape == (4, env.num_arms, 2)
    assert rollout["action"].abs().max() <= 3.0
