"""Trajectory sampling over an ensemble's members: exact against a plain loop, and what the
risk term makes a planner choose."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.models import TissueDynamics, TissueDynamicsEnsemble
from tissuerl.planners import CEM, CandidateRollout, MemberRollout, RandomShooting

TISSUE = torch.tensor([[200.0, 200.0], [260.0, 200.0], [200.0, 260.0], [260.0, 260.0]])
ROBOT = torch.tensor([[180.0, 230.0], [280.0, 230.0]])
# Tight walls (12 px from the wrists) so that clamping binds within the horizon.
WS = torch.stack([torch.stack([ROBOT[a] - 12, ROBOT[a] + 12]) for a in range(2)])


def _ensemble(k=3, seed=0) -> TissueDynamicsEnsemble:
    """Members that differ (own seeds, own normalisers), as after bootstrapped training."""
    ens = TissueDynamicsEnsemble(k, seed=seed)
    g = torch.Generator().manual_seed(seed)
    for m in ens.members:
        m.fit_normalization(
            torch.randn(400, 16, generator=g) * 30 + 220, torch.randn(400, 8, generator=g) * 3
        )
    return ens


class Plain(nn.Module):
    """The ensemble's members without ``fused_layers``: the rollout's step-by-step path."""

    def __init__(self, ens):
        super().__init__()
        self.members = nn.ModuleList(_Velocity(m) for m in ens.members)


class _Velocity(nn.Module):
    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def velocity(self, *args):
        return self.inner.velocity(*args)


def _reference(ens, tissue, robot, target, disp, risk, cost_fn=total_error, ws=WS):
    """Every member's own trajectory in a plain loop; mean cost + risk * disagreement."""
    r, horizon, batch, n = disp.shape
    out = torch.empty(horizon, batch, n)
    for b in range(batch):
        for j in range(n):
            paths = []
            for m in ens.members:
                t, w, path = tissue[b], robot[b], []
                for h in range(horizon):
                    new_w = w + disp[:, h, b, j].view(2, 2)
                    new_w = torch.maximum(torch.minimum(new_w, ws[:, 1]), ws[:, 0])
                    t = t + m.velocity(t[None], w[None], (new_w - w)[None])[0]
                    w = new_w
                    path.append(t)
                paths.append(torch.stack(path))  # [H, P, 2]
            paths = torch.stack(paths)  # [K, H, P, 2]
            costs = torch.stack([cost_fn(p, target[b]) for p in paths])  # [K, H]
            spread = (paths - paths.mean(0)).square().sum((-1, -2)).mean(0)  # [H]
            out[:, b, j] = costs.mean(0) + risk * spread
    return out


def _inputs(batch=2, n=6, horizon=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    tissue = TISSUE + torch.randn(batch, 4, 2, generator=g) * 3
    robot = ROBOT.expand(batch, 2, 2).clone()
    target = TISSUE + torch.randn(batch, 4, 2, generator=g) * 8
    disp = torch.randint(-6, 7, (4, horizon, batch, n), generator=g).float()
    return tissue, robot, target, disp


def _worst_point(tissue, target):
    """A cost other than the total error (the rollout's general branch)."""
    return (tissue - target).square().sum(-1).amax(-1)


@pytest.mark.parametrize("risk", [0.0, 1.5, -2.0])
@pytest.mark.parametrize("path", ["fast", "plain"])
@pytest.mark.parametrize("cost_fn", [total_error, _worst_point])
def test_member_rollout_equals_every_member_run_alone(risk, path, cost_fn):
    """Each member follows its own predictions for the whole horizon (not the mean's), with
    the wrists clamped as the env clips them. A rollout that averaged the members, dropped
    one, or mixed their trajectories would rank plans on a different cost than the one
    documented."""
    ens = _ensemble()
    tissue, robot, target, disp = _inputs()
    model = ens if path == "fast" else Plain(ens)
    rollout = MemberRollout(model, cost_fn=cost_fn, workspace_px=WS, risk=risk)
    got = rollout.prefix_costs(tissue, robot, target, disp).clone()
    want = _reference(ens, tissue, robot, target, disp, risk, cost_fn)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-2)


def test_member_rollout_scales_unit_moves_by_each_envs_step():
    """The planners pass unit moves and a per-env step, as to the mean rollout."""
    ens = _ensemble()
    tissue, robot, target, disp = _inputs()
    unit = disp.sign()
    step = torch.tensor([2.0, 5.0])
    rollout = MemberRollout(ens, workspace_px=WS, risk=0.7)
    got = rollout.prefix_costs(tissue, robot, target, unit, step_px=step).clone()
    want = _reference(ens, tissue, robot, target, unit * step.view(1, 1, 2, 1), 0.7)
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("risk", [0.0, 3.0, -3.0])
def test_members_that_agree_predict_what_one_of_them_predicts(risk):
    """No disagreement, no risk: K copies of one model score plans as the model alone."""
    one = _ensemble(1 + 1).members[0]
    ens = _ensemble(3)
    for m in ens.members:
        m.load_state_dict(one.state_dict())
    tissue, robot, target, disp = _inputs()
    got = MemberRollout(ens, workspace_px=WS, risk=risk).prefix_costs(tissue, robot, target, disp)
    want = CandidateRollout(one, workspace_px=WS).prefix_costs(tissue, robot, target, disp)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-3)


class Split(nn.Module):
    """Members that agree on what arm 0 does and disagree on arm 1 (mean gains equal).

    Every point moves by ``arm0 + g_k * arm1`` with ``g_k`` = 0, 1, 2 over the members, so in
    the mean both arms move the tissue alike, but only arm 0's effect is known.
    """

    def __init__(self):
        super().__init__()
        self.members = nn.ModuleList(_Gain(g) for g in (0.0, 1.0, 2.0))


class _Gain(nn.Module):
    def __init__(self, gain):
        super().__init__()
        self.gain = gain

    def velocity(self, tissue_px, robot_px, action):
        move = action[..., 0, :] + self.gain * action[..., 1, :]
        return move[..., None, :].expand(tissue_px.shape)


def _first_move_arm(planner) -> int:
    """Which arm the planner moves first (0 or 1) toward a target one step to the right."""
    tissue = TISSUE[None]
    action = planner.plan(tissue, ROBOT[None], tissue + torch.tensor([5.0, 0.0]))[0]
    moving = action.abs().sum(-1) > 0
    assert int(moving.sum()) == 1, f"expected one arm to move, got {action.tolist()}"
    return int(moving.nonzero()[0])


@pytest.mark.parametrize("cls", [RandomShooting, CEM])
def test_risk_aversion_moves_the_arm_the_members_agree_on(cls):
    """Risk-averse plans use the arm whose effect is known; disagreement-seeking plans
    (exploration) use the arm whose effect the data has not settled. Without the risk term
    in the cost both would pick by the mean, where the arms are equal."""
    kw = dict(horizon=1, step_px=5.0, seed=0, propagation="members")
    n = {"num_candidates": 300}
    if cls is CEM:
        n.update(iterations=2, num_elites=20)
    assert _first_move_arm(cls(Split(), risk=1.0, **kw, **n)) == 0
    assert _first_move_arm(cls(Split(), risk=-3.0, **kw, **n)) == 1


def test_the_expected_cost_already_counts_the_disagreement_once():
    """The contrast with the mean: the ensemble's mean predicts both arms alike, while the
    members' expected cost (risk 0) is higher for the arm they disagree on, by exactly
    their disagreement (|mean - target|² + D)."""
    tissue, robot = TISSUE[None], ROBOT[None]
    target = tissue + torch.tensor([10.0, 0.0])
    # candidate 0 moves arm 0 by +5 px in u, candidate 1 moves arm 1: [2A, H, B, N]
    disp = torch.zeros(4, 1, 1, 2)
    disp[0, 0, 0, 0] = disp[2, 0, 0, 1] = 5.0
    mean = CandidateRollout(_MeanOf(Split())).prefix_costs(tissue, robot, target, disp)
    assert torch.allclose(mean[0, 0, 0], mean[0, 0, 1])
    members = MemberRollout(Split()).prefix_costs(tissue, robot, target, disp)
    spread = 4 * ((0 - 5.0) ** 2 + 0 + (10 - 5.0) ** 2) / 3  # 4 points, gains 0, 1, 2
    torch.testing.assert_close(members[0, 0], mean[0, 0] + torch.tensor([0.0, spread]))


class _MeanOf(nn.Module):
    def __init__(self, ens):
        super().__init__()
        self.ens = ens

    def velocity(self, *args):
        return torch.stack([m.velocity(*args) for m in self.ens.members]).mean(0)


def test_members_propagation_needs_an_ensemble_and_risk_needs_members():
    with pytest.raises(ValueError, match="ensemble"):
        RandomShooting(TissueDynamics(seed=0), propagation="members")
    with pytest.raises(ValueError, match="propagation='members'"):
        RandomShooting(_ensemble(), risk=1.0)
    with pytest.raises(ValueError, match="propagation must be one of"):
        CEM(_ensemble(), propagation="particles")


def test_member_planner_follows_training():
    """Members are trained in place (Adam steps): the fast path must see the new weights."""
    ens = _ensemble()
    planner = RandomShooting(
        ens, num_candidates=64, horizon=3, step_px=5.0, seed=0, propagation="members", risk=1.0
    )
    obs = (TISSUE[None], ROBOT[None], (TISSUE + 6.0)[None])
    planner.plan(*obs)
    before = planner.last_cost.clone()
    with torch.no_grad():
        ens.members[1].net[-1].bias.add_(3.0)  # one member changes its mind
    planner.manual_seed(0)
    planner.plan(*obs)
    assert not torch.allclose(planner.last_cost, before)
