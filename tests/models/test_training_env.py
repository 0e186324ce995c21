"""The paper's world model learns the simulated tissue from random exploration."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.models import DynamicsTrainer, TissueDynamics, r2_score, velocity_targets
from tissuerl.planners import move_displacements, random_moves


@pytest.mark.slow
def test_trained_model_predicts_held_out_velocities():
    from tissuerl.envs import TissueEnv

    num_envs, steps = 16, 125  # 2,000 transitions
    env = TissueEnv(seed=0, batch_size=[num_envs])
    g = torch.Generator().manual_seed(0)

    def explore(td):  # the paper's exploration: uniform discrete moves, step 5 px
        td.set(
            "action", move_displacements(random_moves((num_envs, env.num_arms), generator=g), 5.0)
        )
        return td

    data = env.rollout(steps, explore, break_when_any_done=False)
    assert data.numel() == 2000
    # Hold out whole trajectories (3 of 16 envs), not shuffled steps of the same ones.
    train = data[: num_envs - 3].reshape(-1)
    test = data[num_envs - 3 :].reshape(-1)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(train)), generator=torch.Generator().manual_seed(0)
    )
    rb.extend(train)
    model = TissueDynamics(env.num_points, env.num_arms, seed=0)
    DynamicsTrainer(model, rb).train(500)
    with torch.no_grad():
        pred = model.velocity(test["tissue_px"], test["robot_px"], test["action"])
    r2 = float(r2_score(pred, velocity_targets(test)))
    assert r2 >= 0.8, f"held-out R^2 {r2:.3f}"
