"""The Jacobian servo's documented rules: probes, control law, saturation, records, checks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tissuerl.costs import total_error
from tissuerl.envs.spec import TaskSpec
from tissuerl.planners import JacobianServo


def _linear_step(tissue, robot, action, gain):
    """A linear tissue: its points move by ``gain @ wrist motion``."""
    return tissue + (action.reshape(tissue.shape[0], -1) @ gain.T).view(
        tissue.shape
    ), robot + action


def _probed(servo, gain, tissue, robot, target):
    """Runs the probing moves (and the fit) on a linear tissue; returns the state and actions."""
    actions = []
    for _ in range(4 * robot.shape[-2]):
        action = servo.plan(tissue, robot, target)
        actions.append(action)
        tissue, robot = _linear_step(tissue, robot, action, gain)
    return tissue, robot, actions


@pytest.mark.parametrize(
    "kwargs",
    [
        {"probe_px": 0.0},
        {"probe_px": -1.0},
        {"max_step_px": 0.0},
        {"broyden_rate": 0.0},
        {"broyden_rate": 1.5},
    ],
)
def test_bad_settings_are_refused_with_the_rule(kwargs):
    """A zero probe learns nothing, a zero step limit never moves, a Broyden rate outside
    ``(0, 1]`` does not update or overshoots: each is refused with the valid ranges."""
    with pytest.raises(
        ValueError,
        match=r"^need probe_px > 0, max_step_px > 0 and 0 < broyden_rate <= 1$",
    ):
        JacobianServo(**kwargs)


def test_small_but_valid_settings_are_accepted():
    """Sub-pixel probes and step limits, and the full Broyden rate, are valid settings."""
    servo = JacobianServo(probe_px=0.5, max_step_px=0.5, broyden_rate=1.0)
    assert servo.max_step_px == 0.5 and servo.probe_px == 0.5


def test_probes_each_coordinate_out_and_back():
    """The probes move each wrist coordinate in turn by ``+probe_px`` and then back.

    Probes that did not come back would walk the wrists away from where the episode put them
    (and fit ``J`` far from the operating point).
    """
    gain = torch.randn(6, 6, generator=torch.Generator().manual_seed(0)) * 0.5
    servo = JacobianServo(probe_px=1.5)
    tissue, robot = torch.full((1, 3, 2), 200.0), torch.full((1, 3, 2), 100.0)
    _, end, actions = _probed(servo, gain, tissue, robot, tissue + 10.0)
    assert len(actions) == 12
    for k, action in enumerate(actions):
        expected = torch.zeros(6)
        expected[k // 2] = 1.5 if k % 2 == 0 else -1.5
        torch.testing.assert_close(action.reshape(-1), expected)
    torch.testing.assert_close(end, robot)


def _servo_after_probes(tissue_gain, **kwargs):
    servo = JacobianServo(probe_px=2.0, **kwargs)
    tissue = torch.full((1, 4, 2), 250.0)
    robot = torch.tensor([[[200.0, 200.0], [300.0, 200.0]]])
    target = tissue + 30.0
    tissue, robot, _ = _probed(servo, tissue_gain, tissue, robot, target)
    return servo, tissue, robot, target


def test_command_is_the_documented_damped_least_squares_step():
    """``dr = gain (J^T J + damping^2 I)^-1 J^T (target - tissue)``, as documented.

    With a weakly observed wrist coordinate (a singular value below ``damping``) the damping
    decides how far the servo moves along it: a wrong sign would even reverse that motion.
    """
    gain = torch.zeros(8, 4)
    gain[0::2, 0] = 0.6
    gain[1::2, 1] = 0.4
    gain[0::2, 2] = 0.05  # wrist 1's u barely moves the tissue
    gain[1::2, 3] = 0.5
    servo, tissue, robot, target = _servo_after_probes(
        gain, gain=0.5, damping=0.5, max_step_px=1000.0
    )
    action = servo.plan(tissue, robot, target)
    j = servo.jacobian[0]
    torch.testing.assert_close(j, gain, atol=1e-4, rtol=0)
    error = (target - tissue).reshape(-1)
    expected = 0.5 * torch.linalg.solve(j.T @ j + 0.25 * torch.eye(4), j.T @ error)
    torch.testing.assert_close(action.reshape(-1), expected, atol=1e-4, rtol=1e-4)
    assert action.reshape(-1)[2] > 0  # the weak coordinate still moves toward the target


def _block_gain() -> torch.Tensor:
    """Tissue points 0, 1 follow wrist 0 and points 2, 3 wrist 1, one to one."""
    gain = torch.zeros(8, 4)
    for point in range(4):
        for c in range(2):
            gain[2 * point + c, 2 * (point // 2) + c] = 1.0
    return gain


def test_saturation_is_per_wrist_and_keeps_direction():
    """A command longer than ``max_step_px`` is shortened to it, each wrist on its own.

    The wrist that should move (30, 40) moves (6, 8): ``max_step_px`` along its direction;
    the other, commanded (1, -2), moves exactly that.
    """
    servo, tissue, robot, _ = _servo_after_probes(
        _block_gain(), gain=1.0, damping=0.0, max_step_px=10.0
    )
    shift = torch.tensor([[30.0, 40.0]] * 2 + [[1.0, -2.0]] * 2)
    action = servo.plan(tissue, robot, tissue + shift)
    torch.testing.assert_close(
        action[0], torch.tensor([[6.0, 8.0], [1.0, -2.0]]), atol=1e-3, rtol=0
    )


def test_default_step_limit_is_the_tasks_action_bound():
    """The default servo never commands more than a task's default ``max_step_px`` per wrist,
    and uses all of it for a far target (so the env never clips it, nor slows it down)."""
    servo = JacobianServo(damping=0.0, gain=1.0)
    tissue = torch.full((1, 4, 2), 250.0)
    robot = torch.tensor([[[200.0, 200.0], [300.0, 200.0]]])
    tissue, robot, _ = _probed(servo, _block_gain(), tissue, robot, tissue)
    action = servo.plan(tissue, robot, tissue + 500.0)
    torch.testing.assert_close(action.norm(dim=-1), torch.full((1, 2), TaskSpec().max_step_px))


def test_one_armed_and_three_armed_tasks():
    """Tasks with one or three wrists are served as well as two (probes: ``4 A``)."""
    for arms in (1, 3):
        g = torch.Generator().manual_seed(arms)
        gain = torch.randn(8, 2 * arms, generator=g) * 0.5 + torch.eye(8, 2 * arms)
        servo = JacobianServo(probe_px=2.0, gain=0.5)
        tissue = torch.full((1, 4, 2), 250.0)
        robot = torch.full((1, arms, 2), 150.0)
        offset = torch.randn(1, arms, 2, generator=g) * 5
        target = tissue + (offset.reshape(1, -1) @ gain.T).view(1, 4, 2)
        for _ in range(4 * arms + 30):
            action = servo.plan(tissue, robot, target)
            assert action.shape == (1, arms, 2)
            tissue, robot = _linear_step(tissue, robot, action, gain)
        assert float(total_error(tissue, target)) < 1e-2


def test_broyden_updates_each_env_from_its_own_motion():
    """Two envs batched together: each env's ``J`` is corrected by its own wrist motion only.

    (An update normalised by the motion of the whole batch would correct each env by a
    fraction that depends on what the other env did.)
    """
    g = torch.Generator().manual_seed(3)
    before = torch.randn(8, 4, generator=g) * 0.5
    after = torch.randn(8, 4, generator=g) * 0.5
    servo = JacobianServo(probe_px=2.0, broyden_rate=1.0)
    tissue = torch.full((2, 4, 2), 250.0)
    robot = torch.tensor([[[200.0, 200.0], [300.0, 200.0]]]).expand(2, 2, 2).clone()
    target = tissue + 30.0
    tissue, robot, _ = _probed(servo, before, tissue, robot, target)
    servo.plan(tissue, robot, target)  # fits J
    # An operator moves the wrists: env 0 by 3 px and env 1 by 6 px, one coordinate at a time.
    for k in range(4):
        move = torch.zeros(2, 4)
        move[0, k], move[1, k] = 3.0, -6.0
        tissue = tissue + (move @ after.T).view(2, 4, 2)
        robot = robot + move.view(2, 2, 2)
        servo.plan(tissue, robot, target)
    torch.testing.assert_close(servo.jacobian, after.expand(2, 8, 4), atol=1e-4, rtol=0)


def test_records_the_command_one_step_and_the_error():
    """``last_plan`` is the command ``[B, 1, A, 2]``, ``last_horizon`` an integer 1 per env and
    ``last_cost`` the current total error in px², as for the other planners' logs."""
    servo = JacobianServo(probe_px=2.0)
    tissue = torch.full((2, 4, 2), 100.0)
    target = tissue + torch.tensor([[[1.0, -2.0]], [[3.0, -6.0]]])
    action = servo.plan(tissue, torch.zeros(2, 2, 2), target)
    assert servo.last_plan.shape == (2, 1, 2, 2)
    torch.testing.assert_close(servo.last_plan[:, 0], action)
    assert servo.last_horizon.dtype == torch.long and servo.last_horizon.tolist() == [
        1,
        1,
    ]
    torch.testing.assert_close(servo.last_cost, total_error(tissue, target))
    assert servo.last_cost.tolist() == [20.0, 180.0]


def test_numpy_workspace_gives_float32_commands():
    """A workspace given as a numpy array (float64) still gives float32 commands and plans."""
    ws = np.array([[[0.0, 0.0], [50.0, 50.0]], [[60.0, 0.0], [110.0, 50.0]]])
    servo = JacobianServo(probe_px=2.0, workspace_px=ws)
    action = servo.plan(torch.zeros(1, 4, 2), torch.full((1, 2, 2), 20.0), torch.ones(1, 4, 2))
    assert action.dtype == torch.float32 and servo.last_plan.dtype == torch.float32


@pytest.mark.parametrize("how", ["construct", "positional", "keyword"])
def test_device_is_kept_and_a_move_starts_over(how):
    """``device=`` and ``.to(device)`` are reported by ``servo.device``; a move starts over.

    After the move the servo probes again from the first probe (its ``J`` and pairs belong to
    the old device). ``cpu:0`` compares unequal to ``cpu`` and stands in for a second device.
    """
    device = torch.device("cpu", 0)
    args = (torch.zeros(1, 4, 2), torch.zeros(1, 2, 2), torch.ones(1, 4, 2))
    first_probe = torch.tensor([[[2.0, 0.0], [0.0, 0.0]]])
    if how == "construct":
        servo = JacobianServo(probe_px=2.0, device=device)
    else:
        servo = JacobianServo(probe_px=2.0)
        servo.plan(*args)
        out = servo.to(device) if how == "positional" else servo.to(device=device)
        assert out is servo
    assert servo.device == device
    torch.testing.assert_close(servo.plan(*args), first_probe)
