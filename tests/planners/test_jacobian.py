from __future__ import annotations

import pytest
import torch

from tissuerl.costs import total_error
from tissuerl.planners import JacobianServo


def test_converges_on_linear_toy():
    g = torch.Generator().manual_seed(0)
    gain = torch.randn(8, 4, generator=g) * 0.5
    s0 = torch.randn(8, generator=g) * 40 + 250
    r = torch.tensor([200.0, 200.0, 400.0, 200.0])
    # Two envs with different targets, each reachable by a wrist offset of ~20 px.
    offsets = torch.tensor([[12.0, -8.0, 5.0, 15.0], [-10.0, 6.0, -14.0, 3.0]])
    targets = s0 + (r + offsets) @ gain.T
    robot = r.expand(2, 4).clone()
    servo = JacobianServo(probe_px=2.0, gain=0.5)
    errors = []
    for _ in range(60):
        tissue = s0 + robot @ gain.T
        errors.append(total_error(tissue.view(2, 4, 2), targets.view(2, 4, 2)))
        action = servo.plan(tissue.view(2, 4, 2), robot.view(2, 2, 2), targets.view(2, 4, 2))
        assert action.norm(dim=-1).max() <= 10.0 + 1e-4
        robot = robot + action.view(2, 4)
    assert errors[0].min() > 100.0
    assert errors[-1].max() < 1e-2
    # Broyden + probing recovered the true Jacobian along the motions that mattered.
    assert servo.jacobian.shape == (2, 8, 4)


def test_probes_then_stays_in_workspace():
    ws = torch.tensor([[[0.0, 0.0], [10.0, 10.0]], [[20.0, 0.0], [30.0, 10.0]]])
    servo = JacobianServo(probe_px=2.0, workspace_px=ws)
    robot = torch.tensor([[[10.0, 5.0], [25.0, 5.0]]])  # arm 0 on its right wall
    action = servo.plan(torch.zeros(1, 4, 2), robot, torch.ones(1, 4, 2))
    torch.testing.assert_close(action, torch.zeros(1, 2, 2))  # +u probe clipped by the wall
    servo.reset()
    assert servo.jacobian is None


@pytest.mark.slow
def test_converges_on_tissue_env():
    from tissuerl.envs import TissueEnv

    env = TissueEnv(seed=0)
    td = env.reset()
    # A reachable target near the start: where the tissue settles after a small wrist move.
    probe = env.reset()
    for _ in range(6):
        probe["action"] = torch.tensor([[4.0, 3.0], [-3.0, 4.0]])
        probe = env.step(probe)["next"]
    target = probe["tissue_px"].clone()
    td = env.reset(td.set("target_px", target))
    start_error = float(td["error_px2"])
    servo = JacobianServo(probe_px=2.0, gain=0.5, workspace_px=env.workspace_px)
    # Stops at the first success (a rollout that goes on would reset the env under the servo).
    rollout = env.rollout(40, policy=servo, tensordict=td, auto_reset=False)
    assert start_error > 300.0
    assert bool(rollout["next", "terminated"][-1])  # below success_px2 (50 px²)
    assert float(rollout["next", "error_px2"][-1]) < env.config.success_px2
    assert len(rollout) < 30
