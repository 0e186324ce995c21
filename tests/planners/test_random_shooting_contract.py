"""Random shooting's defaults (the paper's), edge settings, any number of arms, no warnings."""

from __future__ import annotations

import warnings

import pytest
import torch
from planner_toys import LinearToy, enumerate_best

from tissuerl.models import TissueDynamics
from tissuerl.planners import RandomShooting, StepSchedule


def test_defaults_are_the_papers_simulation_mpc():
    """Out of the box: 5,000 candidates over H = 5 with the 5/2/1 px schedule (paper, sim)."""
    planner = RandomShooting(TissueDynamics(seed=0), seed=0)
    assert planner.num_candidates == 5000 and planner.horizon == 5
    assert planner.step_schedule == StepSchedule()
    tissue = torch.rand(1, 4, 2) * 300
    planner.plan(tissue, torch.rand(1, 2, 2) * 300, tissue + 10.0)
    assert planner.last_plan.shape == (1, 5, 2, 2)


def test_a_single_candidate_is_a_valid_budget_and_zero_is_refused():
    """``num_candidates=1`` samples one sequence (a random policy); 0 is refused by name."""
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=1, horizon=3, seed=0)
    tissue = torch.rand(2, 4, 2) * 300
    assert planner.plan(tissue, torch.rand(2, 2, 2) * 300, tissue + 5.0).shape == (
        2,
        2,
        2,
    )
    with pytest.raises(ValueError, match="num_candidates must be >= 1, got 0"):
        RandomShooting(TissueDynamics(seed=0), num_candidates=0)


def test_nothing_is_recorded_before_the_first_plan():
    """``last_moves`` (like ``last_plan``) is ``None`` until the first plan."""
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=10)
    assert planner.last_moves is None and planner.last_plan is None


@pytest.mark.parametrize("arms", [1, 3])
def test_finds_the_enumerated_optimum_with_one_or_three_arms(arms):
    """Tasks with one or three wrists are planned as with two (moves per arm and step)."""
    g = torch.Generator().manual_seed(arms)
    toy = LinearToy(torch.randn(8, 2 * arms, generator=g) * 0.6)
    tissue = torch.rand(4, 2, generator=g) * 100 + 150
    robot = torch.rand(arms, 2, generator=g) * 100 + 150
    target = tissue + torch.randn(4, 2, generator=g) * 3
    planner = RandomShooting(toy, num_candidates=4000, horizon=1, step_px=5.0, seed=0)
    action = planner.plan(tissue[None], robot[None], target[None])
    assert action.shape == (1, arms, 2) and planner.last_moves.shape == (1, 1, arms)
    cost, _, _ = enumerate_best(toy, tissue, robot, target, 5.0, 1)
    assert planner.last_cost.item() == pytest.approx(cost, rel=1e-4, abs=1e-3)


def test_planning_emits_no_warnings():
    """A control loop that calls the planner every period must not fill the log with warnings
    (such as PyTorch's notice that an output buffer of the wrong shape was resized)."""
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=100, horizon=3, seed=0)
    tissue = torch.rand(2, 4, 2) * 300
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(2):
            planner.plan(tissue, torch.rand(2, 2, 2) * 300, tissue + 5.0)
