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
    # The probes fit the true Jacobian of this linear tissue (Broyden then has nothing to fix).
    assert servo.jacobian.shape == (2, 8, 4)
    torch.testing.assert_close(servo.jacobian, gain.expand(2, 8, 4), atol=1e-3, rtol=0)


def _probe(servo, tissue, robot, gain, target):
    """Runs the servo's probing moves on a linear tissue; returns the state after them."""
    for _ in range(4 * robot.shape[-2]):
        action = servo.plan(tissue, robot, target)
        tissue = tissue + (action.reshape(1, -1) @ gain.T).view(tissue.shape)
        robot = robot + action
    return tissue, robot


def test_broyden_update_recovers_a_changed_jacobian():
    """After the tissue stiffens or slackens mid-episode, measured motion corrects ``J``.

    Without the Broyden update the servo keeps the Jacobian it probed at the start and keeps
    commanding wrist moves for a tissue that no longer exists: it overshoots or stalls. Along
    orthogonal wrist motions, Broyden's rank-one rule (rate 1) replaces one column of ``J``
    per motion, so four motions recover the new ``[8, 4]`` Jacobian exactly.
    """
    g = torch.Generator().manual_seed(2)
    before = torch.randn(8, 4, generator=g) * 0.5
    after = torch.randn(8, 4, generator=g) * 0.5  # the tissue after a change of stiffness
    servo = JacobianServo(probe_px=2.0, broyden_rate=1.0)
    tissue = torch.full((1, 4, 2), 250.0)
    robot = torch.tensor([[[200.0, 200.0], [300.0, 200.0]]])
    target = tissue + 30.0
    tissue, robot = _probe(servo, tissue, robot, before, target)
    servo.plan(tissue, robot, target)  # fits J from the probes
    torch.testing.assert_close(servo.jacobian[0], before, atol=1e-3, rtol=0)
    # The wrists are then moved by someone else (teleoperation), one coordinate at a time.
    for k in range(4):
        move = torch.zeros(4)
        move[k] = 3.0 if k % 2 == 0 else -3.0
        tissue = tissue + (move @ after.T).view(1, 4, 2)
        robot = robot + move.view(1, 2, 2)
        servo.plan(tissue, robot, target)
    torch.testing.assert_close(servo.jacobian[0], after, atol=1e-4, rtol=0)


def test_broyden_update_satisfies_the_secant_condition_in_closed_loop():
    """Each control step's measured motion is explained by the updated ``J``: ``J dr = ds``.

    A servo whose update is lost would leave ``J dr`` off by the model error every step, and
    on a tissue that differs from the probed one it keeps the same wrong gains forever.
    """
    g = torch.Generator().manual_seed(4)
    probed = torch.randn(8, 4, generator=g) * 0.5
    true = probed + torch.randn(8, 4, generator=g) * 0.15  # differs from what the probes saw
    servo = JacobianServo(probe_px=2.0, gain=0.5, broyden_rate=1.0)
    tissue = torch.full((1, 4, 2), 250.0)
    robot = torch.tensor([[[200.0, 200.0], [300.0, 200.0]]])
    target = tissue + torch.tensor([[8.0, -5.0], [3.0, 6.0], [-4.0, 2.0], [5.0, 5.0]])
    tissue, robot = _probe(servo, tissue, robot, probed, target)
    prev = None
    secants = 0
    for _ in range(12):
        action = servo.plan(tissue, robot, target)
        if prev is not None:  # this call's update saw the motion since the previous call
            ds, dr = (tissue - prev[0]).reshape(-1), (robot - prev[1]).reshape(-1)
            if dr.norm() > servo.min_motion_px:
                torch.testing.assert_close(servo.jacobian[0] @ dr, ds, atol=1e-3, rtol=0)
                secants += 1
        prev = (tissue.clone(), robot.clone())
        tissue = tissue + (action.reshape(1, -1) @ true.T).view(tissue.shape)
        robot = robot + action
    assert secants >= 5
    assert not torch.allclose(servo.jacobian[0], probed, atol=1e-2)


def test_probes_then_stays_in_workspace():
    ws = torch.tensor([[[0.0, 0.0], [10.0, 10.0]], [[20.0, 0.0], [30.0, 10.0]]])
    servo = JacobianServo(probe_px=2.0, workspace_px=ws)
    robot = torch.tensor([[[10.0, 5.0], [25.0, 5.0]]])  # arm 0 on its right wall
    action = servo.plan(torch.zeros(1, 4, 2), robot, torch.ones(1, 4, 2))
    torch.testing.assert_close(action, torch.zeros(1, 2, 2))  # +u probe clipped by the wall
    servo.reset()
    assert servo.jacobian is None


def test_control_commands_stay_in_the_workspace():
    """After probing, a target beyond a wall drives each wrist onto it, never past it.

    Without the clamp in control mode the servo commands wrists out of their workspace as
    soon as the target pulls them there; on the robot that is a refused or unsafe motion.
    """
    gain = torch.zeros(8, 4)
    gain[0::2, 0] = 1.0  # tissue u follows wrist 0's u
    gain[1::2, 3] = 1.0  # tissue v follows wrist 1's v
    ws = torch.tensor([[[0.0, 0.0], [20.0, 20.0]], [[30.0, 0.0], [50.0, 20.0]]])
    servo = JacobianServo(probe_px=2.0, gain=1.0, max_step_px=10.0, workspace_px=ws)
    robot = torch.tensor([[[10.0, 10.0], [40.0, 10.0]]])
    tissue = torch.full((1, 4, 2), 100.0)
    # Reaching it needs wrist 0 at u = 60 and wrist 1 at v = -30: both beyond their squares.
    target = tissue + torch.tensor([50.0, -40.0])
    at_wall = False
    for _ in range(30):
        action = servo.plan(tissue, robot, target)
        tissue = tissue + (action.reshape(1, -1) @ gain.T).view(tissue.shape)
        robot = robot + action
        assert (robot >= ws[:, 0] - 1e-4).all() and (robot <= ws[:, 1] + 1e-4).all()
        on_walls = (robot[0, 0, 0] - ws[0, 1, 0]).abs() + (robot[0, 1, 1] - ws[1, 0, 1]).abs()
        at_wall = at_wall or bool(on_walls < 1e-4)
    assert servo.jacobian is not None  # the checks above ran in control mode
    assert at_wall  # the walls bound: the target pulled both wrists onto them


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
