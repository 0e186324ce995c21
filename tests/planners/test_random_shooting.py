from __future__ import annotations

import pytest
import torch
from planner_toys import LinearToy, enumerate_best
from tensordict import TensorDict

from tissuerl.costs import total_error
from tissuerl.models import TissueDynamics
from tissuerl.planners import (
    MOVES,
    CandidateRollout,
    RandomShooting,
    StepSchedule,
    best_prefix,
)


def _target(toy, scene, joint_moves, step):
    """A target reached by a given joint-move sequence from the scene's start."""
    t, r = scene["tissue"].clone(), scene["robot"].clone()
    for m in joint_moves:
        new_r = r + MOVES[torch.tensor(m)] * step
        t = t + toy.velocity(t, r, new_r - r)
        r = new_r
    return t


@pytest.mark.parametrize("fast", [False, True])
def test_finds_enumerated_optimum(toy, scene, fast):
    # Target between reachable points, so the optimum is unique and not an exact hit.
    target = _target(toy, scene, [(2, 3), (2, 0)], 5.0) + torch.tensor([1.5, -0.7])
    horizon = 2
    model = toy.as_dynamics() if fast else toy
    planner = RandomShooting(model, num_candidates=8000, horizon=horizon, step_px=5.0, seed=0)
    action = planner.plan(scene["tissue"][None], scene["robot"][None], target[None])
    cost, h_star, moves = enumerate_best(toy, scene["tissue"], scene["robot"], target, 5.0, horizon)
    assert planner.last_cost.item() == pytest.approx(cost, rel=1e-4, abs=1e-3)
    assert int(planner.last_horizon) == h_star
    # The toy commutes (moves in either order cost the same): compare where the wrists end.
    torch.testing.assert_close(MOVES[planner.last_moves[0, :h_star]].sum(0), MOVES[moves].sum(0))
    torch.testing.assert_close(action[0], planner.last_plan[0, 0])


def test_stops_early_when_more_steps_hurt(scene):
    # A constant drift pushes the tissue away every step: after the one move that reaches the
    # target, any longer plan predicts a higher cost, so h* = 1 < H.
    g = torch.Generator().manual_seed(1)
    drift = torch.full((8,), 0.8)
    toy = LinearToy(torch.randn(8, 4, generator=g) * 0.6, drift)
    target = _target(toy, scene, [(2, 4)], 5.0)
    planner = RandomShooting(toy.as_dynamics(), num_candidates=3000, horizon=5, step_px=5.0, seed=0)
    planner.plan(scene["tissue"][None], scene["robot"][None], target[None])
    assert int(planner.last_horizon) == 1
    assert planner.last_cost.item() < 1e-3
    assert planner.last_plan.shape == (1, 5, 2, 2)


def test_clamps_to_workspace_and_matches_enumeration(toy, scene):
    ws = scene["workspace"]
    robot = ws[:, 0] + torch.tensor([1.0, 2.0])  # near the lower-left corner of each square
    target = scene["tissue"] + toy.velocity(
        scene["tissue"], robot, torch.tensor([[-20.0, -20.0], [-20.0, 0.0]])
    )
    planner = RandomShooting(
        toy.as_dynamics(), num_candidates=8000, horizon=2, step_px=5.0, workspace_px=ws, seed=0
    )
    planner.plan(scene["tissue"][None], robot[None], target[None])
    cost, h_star, _ = enumerate_best(toy, scene["tissue"], robot, target, 5.0, 2, workspace=ws)
    assert planner.last_cost.item() == pytest.approx(cost, rel=1e-4, abs=1e-3)
    assert int(planner.last_horizon) == h_star


def test_fast_and_generic_rollouts_agree(scene):
    model = TissueDynamics(seed=0, hidden_sizes=(12, 12))
    feats = torch.randn(500, 16) * 30 + 200
    model.fit_normalization(feats, torch.randn(500, 8) * 2)

    class Wrapped(torch.nn.Module):  # hides fused_layers: generic path
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def velocity(self, *args):
            return self.inner.velocity(*args)

    g = torch.Generator().manual_seed(0)
    disp = torch.randint(-5, 6, (4, 6, 2, 300), generator=g).float()
    # two envs with their own wrists and targets: each env's bias must use its own target
    shift = torch.tensor([0.0, 1.0]).view(2, 1, 1)
    args = (
        scene["tissue"].expand(2, 4, 2),
        scene["robot"] + 4 * shift,
        scene["tissue"] + 3 - 9 * shift,
        disp,
    )
    fast = CandidateRollout(model, workspace_px=scene["workspace"]).prefix_costs(*args).clone()
    generic = CandidateRollout(Wrapped(model), workspace_px=scene["workspace"]).prefix_costs(*args)
    torch.testing.assert_close(fast, generic, rtol=1e-4, atol=1e-2)
    assert not torch.allclose(fast[:, 0], fast[:, 1])
    custom = CandidateRollout(
        model, workspace_px=scene["workspace"], cost_fn=lambda t, g: total_error(t, g) * 2
    )
    torch.testing.assert_close(custom.prefix_costs(*args), 2 * fast, rtol=1e-4, atol=1e-2)
    # displacements in steps of a per-env step size, as RandomShooting passes them
    step = torch.tensor([2.0, 0.5])
    units = (*args[:3], disp / 5.0)
    scaled = CandidateRollout(model, workspace_px=scene["workspace"]).prefix_costs(
        *units, step_px=step
    )
    expected = CandidateRollout(Wrapped(model), workspace_px=scene["workspace"]).prefix_costs(
        *args[:3], disp / 5.0 * step.view(1, 1, 2, 1)
    )
    torch.testing.assert_close(scaled, expected, rtol=1e-4, atol=1e-2)


def test_same_seed_same_plan_and_batches(toy, scene):
    model = toy.as_dynamics()
    targets = torch.stack([_target(toy, scene, [(m, 4 - m)], 5.0) for m in range(3)])
    tissue, robot = scene["tissue"].expand(3, 4, 2), scene["robot"].expand(3, 2, 2)
    plans = []
    for _ in range(2):
        planner = RandomShooting(model, num_candidates=500, horizon=3, step_px=5.0, seed=7)
        planner.plan(tissue, robot, targets)
        plans.append(planner.last_plan.clone())
    torch.testing.assert_close(plans[0], plans[1])
    other = RandomShooting(model, num_candidates=500, horizon=3, step_px=5.0, seed=8)
    other.plan(tissue, robot, targets)
    assert not torch.equal(other.last_plan, plans[0])
    # Each env of the batch solves its own problem: the one-step targets are found exactly.
    for b in range(3):
        assert planner.last_cost[b].item() < 1e-2
        h = int(planner.last_horizon[b])  # float ties may pick [stop, move] over [move]
        net = planner.last_plan[b, :h].sum(0)
        torch.testing.assert_close(net, MOVES[torch.tensor([b, 4 - b])] * 5.0)


def test_tensordict_interface_shapes(toy, scene):
    planner = RandomShooting(toy.as_dynamics(), num_candidates=200, horizon=4, seed=0)
    single = TensorDict(
        tissue_px=scene["tissue"], robot_px=scene["robot"], target_px=scene["tissue"] + 4
    )
    out = planner(single)
    assert out["action"].shape == (2, 2)
    assert planner.last_plan.shape == (4, 2, 2) and planner.last_horizon.shape == ()
    nested = single.expand(2, 3).clone()
    out = planner(nested)
    assert out["action"].shape == (2, 3, 2, 2)
    assert planner.last_moves.shape == (2, 3, 4, 2) and planner.last_cost.shape == (2, 3)


def test_step_schedule_sets_step(toy, scene):
    planner = RandomShooting(
        toy.as_dynamics(), num_candidates=300, horizon=2, step_px=StepSchedule(), seed=0
    )
    far = scene["tissue"] + 20.0  # error 4 * 2 * 400 = 3200 px² -> 5 px
    near = scene["tissue"] + torch.tensor([2.0, 2.0])  # 32 px² -> 1 px
    planner.plan(
        scene["tissue"].expand(2, 4, 2), scene["robot"].expand(2, 2, 2), torch.stack([far, near])
    )
    steps = planner.last_plan.abs().amax(dim=(1, 2, 3))
    torch.testing.assert_close(steps, torch.tensor([5.0, 1.0]))


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_plans_on_cuda(toy, scene):
    model = TissueDynamics(seed=0)
    planner = RandomShooting(
        model, num_candidates=2000, horizon=5, workspace_px=scene["workspace"], seed=0
    )
    planner.to("cuda")
    td = (
        TensorDict(
            tissue_px=scene["tissue"], robot_px=scene["robot"], target_px=scene["tissue"] + 5
        )
        .expand(3)
        .clone()
    )
    out = planner(td.to("cuda"))
    assert out["action"].device.type == "cuda" and out["action"].shape == (3, 2, 2)
    assert planner.last_plan.device.type == "cuda"
    # The toy optimum is found on the GPU as on the CPU.
    fast = RandomShooting(
        toy.as_dynamics(), num_candidates=8000, horizon=2, step_px=5.0, seed=0, device="cuda"
    )
    target = _target(toy, scene, [(2, 3), (2, 0)], 5.0)
    fast.plan(scene["tissue"][None].cuda(), scene["robot"][None].cuda(), target[None].cuda())
    assert fast.last_cost.item() < 1e-2


def test_sampled_moves_are_uniform_and_independent():
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=50_000, horizon=6, seed=3)
    moves = (planner._sample_moves((2, 6, 1, 50_000)) + 2).long()  # [A, H, B, N], 0..4
    freq = torch.bincount(moves.flatten(), minlength=5) / moves.numel()
    assert (freq - 0.2).abs().max() < 0.003  # 600,000 draws: standard error 0.0005
    # pairs of arms, of consecutive steps and of steps two apart (here, digits k and k + 1 of
    # the same random draw) are uniform over 25: the moves are independent
    pairs = [(moves[0], moves[1]), (moves[:, :-1], moves[:, 1:]), (moves[:, :-2], moves[:, 2:])]
    for a, b in pairs:
        joint = torch.bincount((a * 5 + b).flatten(), minlength=25) / a.numel()
        assert (joint - 0.04).abs().max() < 0.004, joint  # standard error < 0.0005


def test_fast_path_follows_in_place_model_updates(scene):
    model = TissueDynamics(seed=0)
    rollout = CandidateRollout(model, workspace_px=scene["workspace"])
    disp = torch.randint(-5, 6, (4, 3, 1, 200), generator=torch.Generator().manual_seed(0))
    args = (scene["tissue"][None], scene["robot"][None], scene["tissue"][None] + 5, disp.float())

    def fresh():
        return CandidateRollout(model, workspace_px=scene["workspace"]).prefix_costs(*args)

    before = rollout.prefix_costs(*args).clone()
    with torch.no_grad():
        model.linear_layers()[0].weight.mul_(1.5)  # what an optimiser step does
    after = rollout.prefix_costs(*args).clone()
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, fresh())
    model.load_state_dict(TissueDynamics(seed=1).state_dict())
    model.fit_normalization(torch.randn(100, 16) * 20 + 200, torch.randn(100, 8))
    torch.testing.assert_close(rollout.prefix_costs(*args).clone(), fresh())


def test_best_prefix_ties_go_to_the_shortest_prefix_then_the_lowest_candidate():
    """Equal predicted costs: stop early, and pick candidates deterministically.

    A planner that took the longest of equally good prefixes would report a longer ``h*`` and
    keep the wrists moving (and the model extrapolating) for no predicted gain.
    """
    costs = torch.tensor(
        [
            [[5.0, 3.0, 4.0], [2.0, 9.0, 9.0]],  # h = 1
            [[3.0, 6.0, 3.0], [2.0, 2.0, 9.0]],  # h = 2
            [[3.0, 3.0, 8.0], [1.0, 9.0, 9.0]],  # h = 3
        ]
    )  # [H=3, B=2, N=3]: env 0 reaches 3.0 at h = 1, 2 and 3; env 1 is best at h = 3
    h_index, cand, cost = best_prefix(costs)
    assert h_index.tolist() == [0, 2]
    assert cand.tolist() == [1, 0]
    assert cost.tolist() == [3.0, 1.0]
    # Ties between candidates at the chosen prefix go to the lowest index.
    h_index, cand, _ = best_prefix(torch.tensor([[[7.0, 2.0, 2.0]], [[2.0, 2.0, 9.0]]]))
    assert (h_index.item(), cand.item()) == (0, 1)


def test_planner_stops_at_the_target_instead_of_idling_on(scene):
    """A target one move away: ``h* = 1``, although longer prefixes (then stop) tie with it.

    On this drift-free toy a plan that makes that move and then stops, or reaches the same
    place by other moves, costs the same at every later prefix (gains in halves and whole
    pixels keep float32 exact, so the ties are exact); the shortest must win: ``h* = 1``.
    """
    g = torch.Generator().manual_seed(0)
    toy = LinearToy(torch.randint(-2, 3, (8, 4), generator=g) * 0.5)
    target = _target(toy, scene, [(2, 4)], 5.0) + torch.tensor([0.25, -0.5])
    args = (scene["tissue"][None], scene["robot"][None], target[None])
    planner = RandomShooting(toy, num_candidates=4000, horizon=4, step_px=5.0, seed=0)
    planner.plan(*args)
    one_move = float(total_error(_target(toy, scene, [(2, 4)], 5.0), target))
    assert planner.last_cost.item() == pytest.approx(one_move, abs=1e-4)
    assert int(planner.last_horizon) == 1
    assert planner.last_moves[0, 0].tolist() == [2, 4]
