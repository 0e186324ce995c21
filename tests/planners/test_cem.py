from __future__ import annotations

import pytest
import torch
from planner_toys import CostRecorder, LinearToy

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


def test_cem_is_seeded_and_reset_forgets_the_warm_start(toy, scene):
    """Same seed, same plan; ``reset`` drops the distribution a warm start would reuse.

    (What the warm start does is checked below against a closed loop and the documented
    shift; from an unchanged state the shifted plan is no guarantee of a lower cost.)
    """
    target = _far_targets(toy, scene, 4, 1, seed=1)
    args = (scene["tissue"][None], scene["robot"][None], target)
    a = CEM(toy.as_dynamics(), num_candidates=100, iterations=3, horizon=4, step_px=5.0, seed=3)
    b = CEM(toy.as_dynamics(), num_candidates=100, iterations=3, horizon=4, step_px=5.0, seed=3)
    torch.testing.assert_close(a.plan(*args), b.plan(*args))
    torch.testing.assert_close(a.probs, b.probs)
    assert a.probs.shape == (1, 4, 2, 5)
    a.reset()
    assert a.probs is None
    # After a reseed (which resets), a planner repeats its first call exactly: no candidate of
    # the previous episode leaks in (few candidates, so each one shows in the elites).
    small = dict(num_candidates=4, num_elites=2, iterations=1, horizon=4, step_px=5.0, seed=3)
    d, c = CEM(toy.as_dynamics(), **small), CEM(toy.as_dynamics(), **small)
    d.plan(*args)
    d.plan(*args)
    d.manual_seed(3)
    torch.testing.assert_close(d.plan(*args), c.plan(*args))
    torch.testing.assert_close(d.probs, c.probs)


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


TISSUE = torch.tensor([[200.0, 200.0], [260.0, 200.0], [200.0, 260.0], [260.0, 260.0]])
ROBOT = torch.tensor([[180.0, 230.0], [280.0, 230.0]])


def _batch_targets(toy, batch, horizon, seed):
    """``[B, P, 2]`` targets, each reached by its own random ``horizon``-move sequence."""
    g = torch.Generator().manual_seed(seed)
    moves = torch.randint(0, 5, (batch, horizon, 2), generator=g)
    net = (MOVES[moves] * 5.0).sum(1)
    return TISSUE + toy.velocity(TISSUE.expand(batch, 4, 2), None, net)


def _closed_loop(planner, toy, target, steps):
    """MPC on the toy itself (a perfect model): ``(cost, h*)`` per call, each ``[steps, B]``."""
    batch = target.shape[0]
    tissue, robot = TISSUE.expand(batch, 4, 2).clone(), ROBOT.expand(batch, 2, 2).clone()
    costs, horizons = [], []
    for _ in range(steps):
        action = planner.plan(tissue, robot, target)
        costs.append(planner.last_cost.clone())
        horizons.append(planner.last_horizon.clone())
        tissue = tissue + toy.velocity(tissue, robot, action)
        robot = robot + action
    return torch.stack(costs), torch.stack(horizons)


@pytest.mark.parametrize("kind", ["cem", "gaussian"])
def test_warm_start_never_predicts_worse_than_the_plan_it_is_following(toy, kind):
    """With a perfect model, the shifted previous plan is a candidate: the cost cannot rise.

    After executing the first move of a plan whose best prefix was ``h* >= 2`` moves, the rest
    of that plan still reaches the same predicted cost. A planner that forgets its previous
    solution (no warm start) with a small budget loses it and jumps between plans: the
    closed-loop cost goes up and down instead of down.
    """
    target = _batch_targets(toy, 6, 8, seed=11)
    common = dict(num_candidates=8, num_elites=2, iterations=2, horizon=8, seed=0)
    if kind == "cem":
        planner = CEM(toy.as_dynamics(), step_px=5.0, **common)
    else:
        planner = GaussianCEM(toy.as_dynamics(), max_step_px=5.0, **common)
    costs, horizons = _closed_loop(planner, toy, target, steps=8)
    followed = horizons[:-1] >= 2
    assert followed.sum() >= 10  # the property is exercised, not vacuous
    rise = costs[1:] - costs[:-1]
    assert (rise[followed] <= 1e-3).all(), rise[followed].max()


def test_cem_warm_start_shifts_the_distribution_and_mixes_it_with_uniform(toy):
    """The next call starts from this call's probabilities one step later, half uniform.

    Without it each period's CEM starts from scratch (uniform), and with the paper's small
    budgets the plan it finds changes from period to period instead of being refined.
    With one iteration, one elite and ``smoothing`` ``s``, the second call's probabilities are
    ``s * start + (1 - s) * onehot(its elite)``, where ``start`` is the documented warm start
    (the elite itself is any of the equally good candidates, so only its one-hot form is checked).
    """
    target = _batch_targets(toy, 3, 5, seed=2)
    args = (TISSUE.expand(3, 4, 2), ROBOT.expand(3, 2, 2), target)
    planner = CEM(
        toy.as_dynamics(),
        num_candidates=50,
        num_elites=1,
        iterations=1,
        smoothing=0.5,
        min_prob=1e-4,
        horizon=5,
        step_px=5.0,
        seed=1,
    )
    planner.plan(*args)
    first = planner.probs.clone()
    planner.plan(*args)
    uniform = torch.full_like(first, 0.2)
    start = 0.5 * torch.cat([first[:, 1:], uniform[:, :1]], 1) + 0.5 * uniform
    # What is left after the warm start is one elite's moves: a one-hot row per step and arm.
    elite = (planner.probs - 0.5 * start) / 0.5
    torch.testing.assert_close(elite, torch.nn.functional.one_hot(elite.argmax(-1), 5).float())
    cold = (planner.probs - 0.5 * uniform) / 0.5  # what a cold start would leave
    assert (cold - cold.round()).abs().max() > 0.1


def test_kept_elites_are_never_lost_between_iterations(toy):
    """With ``keep_elites``, no env's best or elite threshold gets worse from one iteration on.

    The carried elites are candidates of the next iteration, so its ``num_elites`` best can
    only be as good or better. Without the carry (or with elites of the wrong env carried, as
    a batched indexing slip does) good sequences found early are lost to sampling.
    """
    batch, horizon, iterations, elites = 8, 6, 5, 5
    target = _batch_targets(toy, batch, horizon, seed=7)
    recorder = CostRecorder()
    planner = CEM(
        toy.as_dynamics(),
        num_candidates=30,
        num_elites=elites,
        iterations=iterations,
        horizon=horizon,
        step_px=5.0,
        cost_fn=recorder,
        seed=0,
    )
    planner.plan(TISSUE.expand(batch, 4, 2), ROBOT.expand(batch, 2, 2), target)
    ranked = recorder.scores(iterations, horizon).sort(-1).values  # [it, B, N]
    for k in (0, elites - 1):  # the best and the last elite
        assert (ranked[1:, :, k] <= ranked[:-1, :, k] + 1e-4).all(), k
    torch.testing.assert_close(planner.last_cost, ranked[-1, :, 0])


@pytest.mark.parametrize("kind", ["cem", "gaussian"])
def test_each_env_moves_toward_its_own_elites_in_a_batch(toy, kind):
    """In a batch, an iteration's new samples are much better than the previous ones, per env.

    With ``smoothing=0`` the second iteration samples around the first one's elites of the
    same env, so its median candidate beats the first iteration's median by far. If the
    elites of one env were taken from another env's ranking, the update would follow random
    candidates and a batched planner would plan no better than random shooting.
    """
    batch, horizon = 8, 4
    target = _batch_targets(toy, batch, horizon, seed=7)
    recorder = CostRecorder()
    common = dict(
        num_candidates=200, num_elites=20, iterations=2, horizon=horizon, smoothing=0.0, seed=0
    )
    if kind == "cem":
        planner = CEM(toy.as_dynamics(), step_px=5.0, keep_elites=False, cost_fn=recorder, **common)
    else:
        planner = GaussianCEM(toy.as_dynamics(), max_step_px=5.0, cost_fn=recorder, **common)
    planner.plan(TISSUE.expand(batch, 4, 2), ROBOT.expand(batch, 2, 2), target)
    median = recorder.scores(2, horizon).median(-1).values  # [it, B]
    assert (median[1] < 0.85 * median[0]).all(), median[1] / median[0]


def test_min_prob_floor_keeps_every_move_possible(toy):
    """After any update every move keeps at least ``min_prob`` (before renormalising).

    With one elite and no smoothing the elite frequencies are one-hot: without the floor the
    other four moves get probability 0 and are never sampled again, so neither later
    iterations nor the warm-started next call can correct an early wrong choice.
    """
    target = _batch_targets(toy, 2, 4, seed=3)
    planner = CEM(
        toy.as_dynamics(),
        num_candidates=40,
        num_elites=1,
        iterations=3,
        smoothing=0.0,
        min_prob=0.02,
        horizon=4,
        step_px=5.0,
        seed=0,
    )
    planner.plan(TISSUE.expand(2, 4, 2), ROBOT.expand(2, 2, 2), target)
    floor = 0.02 / (1.0 + 5 * 0.02)  # clamped to 0.02, then divided by the sum (<= 1.1)
    assert planner.probs.min() >= floor - 1e-6
    torch.testing.assert_close(planner.probs.sum(-1), torch.ones(2, 4, 2))
    # Each step's elite move holds the rest: the floor binds, it is not a no-op here.
    assert planner.probs.max(-1).values.min() > 0.85


def test_gaussian_cem_needs_two_elites_for_a_spread(toy):
    """One elite has no spread (its sample std is NaN): refuse it rather than plan with NaN.

    With ``num_elites=1`` every iteration after the first sampled NaN displacements, so the
    planner silently returned its first iteration's random-shooting plan.
    """
    with pytest.raises(ValueError, match="num_elites >= 2"):
        GaussianCEM(toy.as_dynamics(), num_candidates=10, num_elites=1)


@pytest.mark.parametrize("kind", ["random", "cem", "gaussian"])
def test_when_no_prefix_predicts_better_every_planner_takes_the_shortest(toy, kind):
    """A cost that ties everywhere (here: no plan changes it) gives ``h* = 1`` in every env.

    Ties go to the shortest prefix: a planner that broke them toward the longest would
    report ``h* = H`` and commit to moves that predict no gain (CEM and GaussianCEM score
    candidates with their own prefix minimum, so each is checked, not only ``best_prefix``).
    """

    def flat(tissue, target):  # the same cost for every state: every prefix ties
        return torch.zeros(tissue.shape[:-2], device=tissue.device)

    common = dict(num_candidates=64, horizon=5, cost_fn=flat, seed=0)
    if kind == "random":
        planner = RandomShooting(toy.as_dynamics(), step_px=5.0, **common)
    elif kind == "cem":
        planner = CEM(toy.as_dynamics(), num_elites=8, step_px=5.0, **common)
    else:
        planner = GaussianCEM(toy.as_dynamics(), num_elites=8, max_step_px=5.0, **common)
    target = _batch_targets(toy, 3, 5, seed=0)
    planner.plan(TISSUE.expand(3, 4, 2), ROBOT.expand(3, 2, 2), target)
    assert planner.last_horizon.tolist() == [1, 1, 1]
    assert planner.last_cost.tolist() == [0.0, 0.0, 0.0]
