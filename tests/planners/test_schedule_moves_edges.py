"""The step schedule's and the moves' contracts at their edges: shapes, dtypes, devices, errors."""

from __future__ import annotations

import pytest
import torch

from tissuerl.planners import StepSchedule, move_displacements, random_moves


def test_moves_and_steps_stay_on_the_callers_device():
    """Sampled moves, their displacements and scheduled steps live where the caller's data is.

    On a GPU, moves or steps made on the CPU would fail to index or scale the candidates (or
    cost a copy of every candidate each control period). PyTorch's ``meta`` device checks the
    placement on any machine.
    """
    moves = random_moves((3, 2), device="meta")
    assert moves.device.type == "meta" and moves.dtype == torch.int64
    disp = move_displacements(moves, 5.0)
    assert disp.device.type == "meta" and disp.shape == (3, 2, 2)
    for schedule in (StepSchedule(), StepSchedule(thresholds_px2=(), steps_px=(3.0,))):
        steps = schedule(torch.zeros(4, device="meta"))
        assert steps.device.type == "meta" and steps.shape == (4,)


def test_schedule_keeps_the_shape_of_any_batch_of_errors():
    """One env (a 0-d error) and a ``[2, 3]`` grid of envs get steps of their own shape.

    An env with ``batch_size=()`` gives a 0-d error; nested batches give several axes.
    """
    s = StepSchedule()
    assert s(torch.tensor(400.0)).shape == () and float(s(torch.tensor(20.0))) == 1.0
    grid = torch.tensor([[400.0, 100.0, 20.0], [10.0, 150.0, 151.0]])
    torch.testing.assert_close(s(grid), torch.tensor([[5.0, 2.0, 1.0], [1.0, 2.0, 5.0]]))


def test_integer_steps_give_float_steps():
    """``steps_px=(8, 4)`` written as integers still gives float32 steps (they scale moves)."""
    s = StepSchedule(thresholds_px2=(150,), steps_px=(8, 4))
    out = s(torch.tensor([200.0, 20.0]))
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, torch.tensor([8.0, 4.0]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"thresholds_px2": (150.0,), "steps_px": (5.0,)}, "one more step than thresholds"),
        ({"thresholds_px2": (150.0, 150.0), "steps_px": (5.0, 2.0, 1.0)}, "decrease strictly"),
        ({"thresholds_px2": (150.0,), "steps_px": (5.0, 0.0)}, "must be positive"),
    ],
)
def test_schedule_errors_say_what_is_wrong(kwargs, message):
    """Equal thresholds (an empty band) and a zero step (a planner that never moves) are refused,
    with a message naming the rule broken."""
    with pytest.raises(ValueError, match=message):
        StepSchedule(**kwargs)
