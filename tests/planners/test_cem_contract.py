"""The CEM planners' settings checks, records, workspace, arms, and documented update rules."""

from __future__ import annotations

import pytest
import torch
from planner_toys import CostRecorder, LinearToy, enumerate_best

from tissuerl.costs import total_error
from tissuerl.envs.spec import TaskSpec
from tissuerl.planners import CEM, MOVES, GaussianCEM

TISSUE = torch.tensor([[200.0, 200.0], [260.0, 200.0], [200.0, 260.0], [260.0, 260.0]])
ROBOT = torch.tensor([[180.0, 230.0], [280.0, 230.0]])


def _toy(seed=3, arms=2):
    return LinearToy(torch.randn(8, 2 * arms, generator=torch.Generator().manual_seed(seed)) * 0.6)


def _target(toy, move):
    return TISSUE + toy.velocity(TISSUE, None, move)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"num_candidates": 10, "num_elites": 11},
            r"need 1 <= num_elites <= num_candidates",
        ),
        (
            {"num_candidates": 10, "num_elites": 0},
            r"need 1 <= num_elites <= num_candidates",
        ),
        ({"iterations": 0}, r"iterations must be >= 1, got 0"),
        ({"smoothing": 1.0}, r"smoothing .* must be in \[0, 1\)"),
        ({"smoothing": -0.1}, r"smoothing .* must be in \[0, 1\)"),
    ],
)
@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_bad_settings_are_refused_with_the_rule(cls, kwargs, message):
    """``smoothing=1`` would never update; more elites than candidates cannot be chosen."""
    with pytest.raises(ValueError, match=message):
        cls(_toy().as_dynamics(), **kwargs)


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_every_candidate_may_be_an_elite(cls):
    """``num_elites == num_candidates`` is valid (the update then follows all samples)."""
    planner = cls(_toy().as_dynamics(), num_candidates=8, num_elites=8, iterations=2, seed=0)
    target = _target(_toy(), torch.tensor([[5.0, 0.0], [0.0, 5.0]]))
    assert planner.plan(TISSUE[None], ROBOT[None], target[None]).shape == (1, 2, 2)


def test_gaussian_step_limit_is_checked_and_defaults_to_the_tasks_bound():
    """``max_step_px`` must be positive (sub-pixel is fine); its default is the task's bound,
    and it is the step the training logs report (``step_schedule``)."""
    with pytest.raises(ValueError, match="max_step_px must be positive, got 0"):
        GaussianCEM(_toy().as_dynamics(), max_step_px=0.0)
    assert GaussianCEM(_toy().as_dynamics(), max_step_px=0.5).max_step_px == 0.5
    default = GaussianCEM(_toy().as_dynamics())
    assert default.max_step_px == TaskSpec().max_step_px
    torch.testing.assert_close(
        GaussianCEM(_toy().as_dynamics(), max_step_px=7.0).step_schedule(torch.tensor([1e4, 1.0])),
        torch.tensor([7.0, 7.0]),
    )


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_default_horizon_is_the_papers_simulation_horizon(cls):
    """Like random shooting, the CEM planners look H = 5 periods ahead by default (paper, sim)."""
    planner = cls(_toy().as_dynamics(), num_candidates=20, num_elites=4, seed=0)
    planner.plan(TISSUE[None], ROBOT[None], TISSUE[None] + 5.0)
    assert planner.horizon == 5 and planner.last_plan.shape == (1, 5, 2, 2)


def test_gaussian_initial_spread_is_as_documented():
    """``init_std_px`` is used when given, and is ``max_step_px / 2`` by default."""
    model = _toy().as_dynamics()
    assert GaussianCEM(model, max_step_px=8.0).init_std_px == 4.0
    assert GaussianCEM(model, max_step_px=8.0, init_std_px=1.5).init_std_px == 1.5


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_records_and_state_before_and_after_planning(cls):
    """Nothing is recorded before the first plan and after ``reset``; after a plan the records
    are consistent (CEM's ``last_moves`` are the moves of ``last_plan``)."""
    planner = cls(_toy().as_dynamics(), num_candidates=30, num_elites=5, iterations=2, seed=0)
    assert planner.last_plan is None
    if cls is CEM:
        assert planner.last_moves is None
    else:
        assert planner.std is None and planner.mean is None
    target = _target(_toy(), torch.tensor([[5.0, -5.0], [0.0, 5.0]]))
    planner.plan(TISSUE.expand(2, 4, 2), ROBOT.expand(2, 2, 2), target.expand(2, 4, 2))
    if cls is CEM:
        step = planner.last_plan.abs().amax(dim=(1, 2, 3)).view(2, 1, 1, 1)
        torch.testing.assert_close(MOVES[planner.last_moves] * step, planner.last_plan)
    else:
        assert planner.std.shape == (4, planner.horizon, 2, 1) and (planner.std > 0).all()
        planner.reset()
        assert planner.std is None and planner.mean is None and planner.last_plan is None


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_candidates_are_clamped_to_the_workspace(cls):
    """A target beyond a wall: the predicted cost is that of the best plan *inside* the walls.

    A planner that ignored the workspace would predict reaching the target and command wrist
    moves the env then clips, so its plans would not do what it predicted.
    """
    toy = _toy()
    ws = torch.stack([ROBOT - 1.0, ROBOT + 1.0], 1)  # 1 px of room around each wrist
    target = _target(toy, torch.tensor([[10.0, 0.0], [0.0, -10.0]]))
    kwargs = {"step_px": 5.0} if cls is CEM else {"max_step_px": 5.0}
    planner = cls(
        toy.as_dynamics(),
        num_candidates=300,
        num_elites=30,
        horizon=2,
        workspace_px=ws,
        seed=0,
        **kwargs,
    )
    planner.plan(TISSUE[None], ROBOT[None], target[None])
    inside, _, _ = enumerate_best(toy, TISSUE, ROBOT, target, 5.0, 2, workspace=ws)
    assert inside > 1.0
    assert planner.last_cost.item() >= inside * 0.8


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
@pytest.mark.parametrize("arms", [1, 3])
def test_one_and_three_arms(cls, arms):
    """Tasks with one or three wrists are planned as with two."""
    toy = _toy(arms, arms)
    move = torch.zeros(arms, 2)
    move[0, 0] = 5.0
    target = TISSUE + toy.velocity(TISSUE, None, move)
    kwargs = {"step_px": 5.0} if cls is CEM else {"max_step_px": 5.0}
    planner = cls(
        toy.as_dynamics(),
        num_candidates=200,
        num_elites=20,
        horizon=2,
        seed=0,
        **kwargs,
    )
    action = planner.plan(TISSUE[None], torch.full((1, arms, 2), 200.0), target[None])
    assert action.shape == (1, arms, 2) and planner.last_plan.shape == (1, 2, arms, 2)
    assert planner.last_cost.item() < 0.1 * float(total_error(TISSUE, target))


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_device_given_at_construction_is_kept(cls):
    """``device=`` is where the planner computes (``cpu:0`` stands in for a second device)."""
    assert cls(_toy().as_dynamics(), device="cpu:0").device == torch.device("cpu", 0)


def test_gaussian_cem_is_seeded():
    """Same seed, same plan: runs are reproducible."""
    target = _target(_toy(), torch.tensor([[5.0, -5.0], [3.0, 5.0]]))[None]
    plans = [
        GaussianCEM(_toy().as_dynamics(), num_candidates=20, num_elites=4, seed=4).plan(
            TISSUE[None], ROBOT[None], target
        )
        for _ in range(2)
    ]
    torch.testing.assert_close(plans[0], plans[1])


@pytest.mark.parametrize("cls", [CEM, GaussianCEM])
def test_returns_the_best_of_all_iterations(cls):
    """Without kept elites a later iteration can sample worse than an earlier one; the planner
    still returns the best (candidate, h*) seen in any iteration, as documented."""
    iterations, horizon = 4, 3
    recorder = CostRecorder()
    kwargs = {"step_px": 5.0, "keep_elites": False} if cls is CEM else {"max_step_px": 5.0}
    planner = cls(
        _toy().as_dynamics(),
        num_candidates=3,
        num_elites=1 if cls is CEM else 2,
        iterations=iterations,
        horizon=horizon,
        cost_fn=recorder,
        seed=0,
        **kwargs,
    )
    g = torch.Generator().manual_seed(9)
    target = TISSUE + torch.randn(8, 4, 2, generator=g) * 8
    planner.plan(TISSUE.expand(8, 4, 2), ROBOT.expand(8, 2, 2), target)
    costs = torch.stack(recorder.costs).view(iterations, horizon, 8, 3)
    scores = costs.amin(1).amin(-1)  # [iteration, env]: the best prefix of the best candidate
    torch.testing.assert_close(planner.last_cost, scores.amin(0))
    assert (scores[-1] > scores.amin(0)).any()  # some env's last iteration was not its best


def test_cem_warm_start_with_a_single_candidate_follows_its_plan():
    """With one candidate the warm start *is* the candidate: the shifted previous plan.

    The second call then predicts (on a perfect model) the cost its first call predicted for
    the rest of the plan, after the first move was made.
    """
    toy = _toy()
    target = _target(toy, torch.tensor([[10.0, 5.0], [-5.0, 10.0]]))[None]
    planner = CEM(
        toy.as_dynamics(),
        num_candidates=1,
        num_elites=1,
        iterations=1,
        horizon=4,
        seed=0,
    )
    tissue, robot = TISSUE[None], ROBOT[None]
    action = planner.plan(tissue, robot, target)
    first = planner.last_plan.clone()
    tissue = tissue + toy.velocity(tissue, robot, action)
    planner.plan(tissue, robot + action, target)
    torch.testing.assert_close(planner.last_plan[0, :3], first[0, 1:])


def test_gaussian_warm_start_is_used_with_a_single_iteration():
    """With one iteration per call, the shifted previous plan is still a candidate, so on a
    perfect model the predicted cost never rises while the plan is followed."""
    toy = _toy()
    g = torch.Generator().manual_seed(11)
    target = TISSUE + torch.randn(6, 4, 2, generator=g) * 6
    planner = GaussianCEM(
        toy.as_dynamics(),
        num_candidates=6,
        num_elites=2,
        iterations=1,
        horizon=6,
        max_step_px=5.0,
        seed=0,
    )
    tissue, robot = TISSUE.expand(6, 4, 2).clone(), ROBOT.expand(6, 2, 2).clone()
    costs, horizons = [], []
    for _ in range(6):
        action = planner.plan(tissue, robot, target)
        costs.append(planner.last_cost.clone())
        horizons.append(planner.last_horizon.clone())
        tissue = tissue + toy.velocity(tissue, robot, action)
        robot = robot + action
    costs, followed = torch.stack(costs), torch.stack(horizons)[:-1] >= 2
    assert followed.sum() >= 6
    rise = (costs[1:] - costs[:-1])[followed]
    assert (rise <= 1e-2).all(), rise.max()  # float32 sums of hundreds of px²


def test_gaussian_spread_update_is_the_documented_mix():
    """``std <- s std + (1 - s) std(elites)``: with every candidate an elite and walls far
    away, one iteration leaves the spread at the samples' own spread, per coordinate."""
    planner = GaussianCEM(
        _toy().as_dynamics(),
        num_candidates=4000,
        num_elites=4000,
        iterations=1,
        smoothing=0.25,
        horizon=2,
        max_step_px=1000.0,
        init_std_px=2.0,
        seed=0,
    )
    target = _target(_toy(), torch.tensor([[5.0, -5.0], [3.0, 5.0]]))[None]
    planner.plan(TISSUE[None], ROBOT[None], target)
    assert planner.std.shape == (4, 2, 1, 1)
    torch.testing.assert_close(planner.std, torch.full((4, 2, 1, 1), 2.0), atol=0.1, rtol=0)


def test_gaussian_mean_update_converges_with_smoothing():
    """With ``smoothing=0.5`` the mean moves halfway to the elites' mean each iteration and
    settles on the one-step optimum: the predicted cost ends near zero."""
    toy = _toy(5)
    move = torch.tensor([[6.0, -3.0], [-4.0, 7.0]])
    target = TISSUE + toy.velocity(TISSUE, None, move)
    planner = GaussianCEM(
        toy.as_dynamics(),
        num_candidates=200,
        num_elites=20,
        iterations=10,
        smoothing=0.5,
        horizon=1,
        max_step_px=10.0,
        seed=0,
    )
    planner.plan(TISSUE[None], ROBOT[None], target[None])
    assert planner.last_cost.item() < 0.5
