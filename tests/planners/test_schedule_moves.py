from __future__ import annotations

import pytest
import torch

from tissuerl.planners import MOVES, StepSchedule, move_displacements, random_moves


def test_paper_schedule():
    s = StepSchedule()
    err = torch.tensor([1000.0, 150.1, 150.0, 100.0, 70.1, 70.0, 10.0])
    torch.testing.assert_close(s(err), torch.tensor([5.0, 5.0, 2.0, 2.0, 2.0, 1.0, 1.0]))


def test_robot_schedule_and_fixed_step():
    s = StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))
    torch.testing.assert_close(s(torch.tensor([200.0, 20.0])), torch.tensor([8.0, 4.0]))
    fixed = StepSchedule(thresholds_px2=(), steps_px=(3.0,))
    torch.testing.assert_close(fixed(torch.tensor([1e6, 0.0])), torch.tensor([3.0, 3.0]))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"thresholds_px2": (70.0, 150.0), "steps_px": (5.0, 2.0, 1.0)},
        {"thresholds_px2": (150.0,), "steps_px": (5.0, 2.0, 1.0)},
        {"thresholds_px2": (150.0,), "steps_px": (5.0, -1.0)},
    ],
)
def test_schedule_rejects_bad_configs(kwargs):
    with pytest.raises(ValueError):
        StepSchedule(**kwargs)


def test_move_order_and_displacements():
    # 0 stop, 1 left (-u), 2 right (+u), 3 up (-v), 4 down (+v)
    torch.testing.assert_close(MOVES, torch.tensor([[0.0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]]))
    moves = torch.tensor([[1, 4], [2, 3]])
    torch.testing.assert_close(
        move_displacements(moves, 5.0), torch.tensor([[[-5.0, 0], [0, 5]], [[5, 0], [0, -5]]])
    )


def test_random_moves_seeded():
    a = random_moves((100, 2), generator=torch.Generator().manual_seed(0))
    b = random_moves((100, 2), generator=torch.Generator().manual_seed(0))
    assert torch.equal(a, b) and a.min() >= 0 and a.max() <= 4
    assert len(a.unique()) == 5
