from __future__ import annotations

import torch
from planner_toys import LinearToy

from tissuerl.planners import CEM, MOVES, GaussianCEM, RandomShooting


def _far_targets(toy, scene, horizon, count, seed):
    """Targets reached by random ``horizon``-move sequences: hard to hit by chance."""
    g = torch.Generator().manual_seed(seed)
    moves = torch.randint(0, 5, (count, horizon, 2), generator=g)
    net = (MOVES[moves] * 5.0).sum(1)  # [count, A, 2]
    return scene["tissue"] + toy.velocity(scene["tissue"].expand(count, 4, 2), None, net)


def test_cem_beats_random_shooting_at_equal_evaluations(toy, scene):
    horizon, count = 10, 12
    targets = _far_targets(toy, scene, horizon, count, seed=0)
    tissue, robot = scene["tissue"].expand(count, 4, 2), scene["robot"].expand(count, 2, 2)
    model = toy.as_dynamics()
    # Equal model evaluations: 2,000 sequences x 10 steps per env for both.
    rs = RandomShooting(model, num_candidates=2000, horizon=horizon, step_px=5.0, seed=0)
    cem = CEM(
        model, num_candidates=500, iterations=4, num_elites=25, horizon=horizon, step_px=5.0, seed=0
    )
    rs.plan(tissue, robot, targets)
    cem.plan(tissue, robot, targets)
    assert cem.last_cost.mean() < 0.7 * rs.last_cost.mean()


def test_cem_warm_start_and_seed(toy, scene):
    target = _far_targets(toy, scene, 4, 1, seed=1)
    args = (scene["tissue"][None], scene["robot"][None], target)
    a = CEM(toy.as_dynamics(), num_candidates=100, iterations=3, horizon=4, step_px=5.0, seed=3)
    b = CEM(toy.as_dynamics(), num_candidates=100, iterations=3, horizon=4, step_px=5.0, seed=3)
    torch.testing.assert_close(a.plan(*args), b.plan(*args))
    first_cost = a.last_cost.clone()
    # Second call from the same state: the shifted previous plan is a candidate, and its
    # (h* - 1)-step tail reaches the same place, so the cost cannot get worse.
    a.plan(*args)
    assert a.last_cost <= first_cost + 1e-4
    assert a.probs.shape == (1, 4, 2, 5)
    a.reset()
    assert a.probs is None


def test_gaussian_cem_approaches_least_squares_optimum(scene):
    g = torch.Generator().manual_seed(5)
    toy = LinearToy(torch.randn(8, 4, generator=g) * 0.6)
    goal_move = torch.tensor([[6.0, -3.0], [-4.0, 7.0]])  # reachable in one step within bounds
    target = scene["tissue"] + toy.velocity(scene["tissue"], None, goal_move)
    planner = GaussianCEM(
        toy.as_dynamics(),
        num_candidates=400,
        iterations=6,
        num_elites=40,
        horizon=3,
        max_step_px=10.0,
        seed=0,
    )
    action = planner.plan(scene["tissue"][None], scene["robot"][None], target[None])
    assert action.abs().max() <= 10.0
    assert planner.last_cost.item() < 2.0
    h = int(planner.last_horizon)
    torch.testing.assert_close(planner.last_plan[0, :h].sum(0), goal_move, atol=1.0, rtol=0)
