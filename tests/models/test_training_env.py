"""The paper's world model learns the simulated tissue from random exploration."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.models import DynamicsTrainer, TissueDynamics, r2_score, velocity_targets
from tissuerl.planners import RandomShooting, move_displacements, random_moves

NUM_ENVS, STEPS = 16, 125  # 2,000 transitions
HELD_OUT = 3  # whole trajectories held out, not shuffled steps of the same ones


@pytest.fixture(scope="module")
def trained():
    from tissuerl.envs import TissueEnv

    env = TissueEnv(seed=0, batch_size=[NUM_ENVS])
    g = torch.Generator().manual_seed(0)

    def explore(td):  # the paper's exploration: uniform discrete moves, step 5 px
        moves = random_moves((NUM_ENVS, env.num_arms), generator=g)
        td.set("action", move_displacements(moves, 5.0))
        return td

    data = env.rollout(STEPS, explore, break_when_any_done=False)
    assert data.numel() == 2000
    train = data[: NUM_ENVS - HELD_OUT].reshape(-1)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(len(train)), generator=torch.Generator().manual_seed(0)
    )
    rb.extend(train)
    model = TissueDynamics(env.num_points, env.num_arms, seed=0)
    DynamicsTrainer(model, rb).train(500)
    return model, data[NUM_ENVS - HELD_OUT :].reshape(-1)


@pytest.mark.slow
def test_trained_model_predicts_held_out_velocities(trained):
    model, test = trained
    with torch.no_grad():
        pred = model.velocity(test["tissue_px"], test["robot_px"], test["action"])
    r2 = float(r2_score(pred, velocity_targets(test)))
    assert r2 >= 0.8, f"held-out R^2 {r2:.3f}"


@pytest.mark.slow
def test_random_shooting_on_trained_model_reaches_target(trained):
    from tissuerl.envs import TissueEnv

    model, _ = trained
    env = TissueEnv(seed=1)
    td = env.reset()
    planner = RandomShooting(model, workspace_px=env.workspace_px, seed=0)  # paper: 5,000 x 5
    rollout = env.rollout(40, policy=planner, tensordict=td, auto_reset=False)
    assert float(td["error_px2"]) > 500.0
    assert bool(rollout["next", "terminated"][-1]), rollout["next", "error_px2"].flatten()
