"""Planners as policies of the simulated tissue environment."""

from __future__ import annotations

import pytest

from tissuerl.models import TissueDynamics
from tissuerl.planners import CEM, GaussianCEM, JacobianServo, RandomShooting

envs = pytest.importorskip("tissuerl.envs")


@pytest.mark.parametrize("batch_size", [(), (2,)])
@pytest.mark.parametrize("kind", ["rs", "cem", "gcem", "servo"])
def test_rollout_with_planner(batch_size, kind):
    env = envs.TissueEnv(seed=0, batch_size=batch_size)
    model = TissueDynamics(env.num_points, env.num_arms, seed=0)
    ws = env.workspace_px
    planner = {
        "rs": lambda: RandomShooting(model, num_candidates=300, horizon=3, workspace_px=ws, seed=0),
        "cem": lambda: CEM(
            model, num_candidates=100, iterations=2, num_elites=10, workspace_px=ws, seed=0
        ),
        "gcem": lambda: GaussianCEM(
            model,
            num_candidates=100,
            iterations=2,
            num_elites=10,
            max_step_px=env.config.max_step_px,
            workspace_px=ws,
            seed=0,
        ),
        "servo": lambda: JacobianServo(workspace_px=ws),
    }[kind]()
    rollout = env.rollout(3, policy=planner)
    assert rollout["action"].shape == (*batch_size, 3, env.num_arms, 2)
    assert rollout["action"].abs().max() <= env.config.max_step_px + 1e-4
    assert planner.last_plan.shape[: len(batch_size)] == batch_size
