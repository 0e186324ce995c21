"""Epsilon-greedy over the discrete joint moves."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.planners import Planner
from tissuerl.training import EpsilonGreedy, MBRLConfig, linear_epsilon


class Constant(Planner):
    """A planner that always answers +0.5 px on every coordinate and counts its calls."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def plan(self, tissue_px, robot_px, target_px):
        self.calls += 1
        return torch.full_like(robot_px, 0.5)


def obs(batch=()):
    return TensorDict(
        tissue_px=torch.zeros(*batch, 4, 2),
        robot_px=torch.zeros(*batch, 2, 2),
        target_px=torch.ones(*batch, 4, 2),
        batch_size=batch,
    )


def test_epsilon_falls_linearly_from_one_to_a_tenth_over_the_budget():
    cfg = MBRLConfig()
    eg = EpsilonGreedy(2, budget=cfg.exploration_actions)
    assert (cfg.eps_start, cfg.eps_end, cfg.exploration_actions) == (1.0, 0.1, 5000)
    assert eg.epsilon(0) == 1.0
    assert eg.epsilon(2500) == pytest.approx(0.55)
    assert eg.epsilon(5000) == pytest.approx(0.1) and eg.epsilon(9000) == pytest.approx(0.1)
    assert linear_epsilon(250, start=1.0, end=0.0, budget=1000) == 0.75


def test_random_actions_are_uniform_joint_moves_at_the_step():
    eg = EpsilonGreedy(2, step_px=5.0, seed=0)
    a = eg.random_action(25_000)
    assert a.shape == (25_000, 2, 2)
    # every arm moves along one axis by exactly 0 or 5 px
    assert bool(((a != 0).sum(-1) <= 1).all()) and set(a.abs().unique().tolist()) == {0.0, 5.0}
    unit = (a / 5.0).round().long()
    move = torch.zeros(25_000, 2, dtype=torch.long)
    move[unit[..., 0] == -1], move[unit[..., 0] == 1] = 1, 2
    move[unit[..., 1] == -1], move[unit[..., 1] == 1] = 3, 4
    counts = torch.bincount(move[:, 0] + 5 * move[:, 1], minlength=25).float()
    assert counts.numel() == 25
    assert float(counts.min()) > 850 and float(counts.max()) < 1150  # 1000 expected each


def test_epsilon_one_never_plans_and_zero_always_plans():
    planner = Constant()
    explore = EpsilonGreedy(2, eps_start=1.0, eps_end=1.0, seed=0)
    action, explored = explore.act(obs((8,)), planner, actions=0)
    assert planner.calls == 0 and bool(explored.all()) and action.shape == (8, 2, 2)
    greedy = EpsilonGreedy(2, eps_start=0.0, eps_end=0.0, seed=0)
    action, explored = greedy.act(obs(), planner, actions=0)
    assert planner.calls == 1 and not bool(explored) and bool((action == 0.5).all())


def test_mixed_batch_plans_only_for_the_exploiting_envs_and_is_seeded():
    def run(seed):
        eg = EpsilonGreedy(2, budget=10, eps_start=0.5, eps_end=0.5, seed=seed)
        return eg.act(obs((64,)), Constant(), actions=3)

    (a1, e1), (a2, e2), (a3, _) = run(1), run(1), run(2)
    assert torch.equal(a1, a2) and torch.equal(e1, e2) and not torch.equal(a1, a3)
    assert 10 < int(e1.sum()) < 54
    assert bool((a1[~e1] == 0.5).all())
    assert not bool((a1[e1] == 0.5).any())


def test_generator_state_round_trip():
    eg = EpsilonGreedy(2, seed=3)
    eg.random_action(5)
    state = eg.state_dict()
    nxt = eg.random_action(5)
    other = EpsilonGreedy(2, seed=99)
    other.load_state_dict(state)
    assert torch.equal(other.random_action(5), nxt)
