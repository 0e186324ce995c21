"""Toy world models whose optimal plans can be enumerated (imported by the planner tests)."""

from __future__ import annotations

import itertools

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.models import TissueDynamics
from tissuerl.planners import MOVES


class LinearToy(nn.Module):
    """Tissue velocity ``M @ action + drift``: no state dependence, enumerable optimum.

    Only ``velocity`` (no ``fused_layers``), so planners take their generic path with it.
    """

    def __init__(self, gain: torch.Tensor, drift: torch.Tensor | None = None) -> None:
        super().__init__()
        self.register_buffer("gain", gain)  # [2P, 2A]
        self.register_buffer("drift", torch.zeros(gain.shape[0]) if drift is None else drift)

    def velocity(self, tissue_px, robot_px, action):
        lead = action.shape[:-2]
        v = action.reshape(*lead, -1) @ self.gain.T + self.drift
        return v.reshape(tissue_px.shape)

    def as_dynamics(self) -> TissueDynamics:
        """The same map as a :class:`TissueDynamics` without hidden layers (the fast path)."""
        s, r = self.gain.shape
        model = TissueDynamics(s // 2, r // 2, hidden_sizes=(), seed=0)
        with torch.no_grad():
            weight = torch.zeros(s, s + 2 * r)
            weight[:, s + r :] = self.gain
            model.net[0].weight.copy_(weight)
            model.net[0].bias.copy_(self.drift)
        return model


def enumerate_best(model, tissue, robot, target, step, horizon, workspace=None):
    """Brute-force best (cost, h*, moves) over every joint-move sequence and prefix."""
    num_arms = robot.shape[-2]
    best = (float("inf"), None, None)
    for seq in itertools.product(range(5**num_arms), repeat=horizon):
        t, r = tissue.clone(), robot.clone()
        moves = []
        for h, joint in enumerate(seq):
            m = torch.tensor([(joint // 5**a) % 5 for a in range(num_arms)])
            moves.append(m)
            new_r = r + MOVES[m] * step
            if workspace is not None:
                new_r = torch.maximum(torch.minimum(new_r, workspace[:, 1]), workspace[:, 0])
            t = t + model.velocity(t, r, new_r - r)
            r = new_r
            c = float(total_error(t, target))
            if c < best[0] - 1e-6:
                best = (c, h + 1, torch.stack(moves))
    return best


class CostRecorder:
    """A cost function (the env's total error) that keeps every candidate cost it returns.

    Planners call it once per step of every iteration with ``[B, N, P, 2]`` positions, so
    ``scores(iterations, horizon)`` gives each candidate's best-prefix score ``[it, B, N]``.
    """

    def __init__(self) -> None:
        self.costs: list[torch.Tensor] = []

    def __call__(self, tissue, target):
        cost = total_error(tissue, target)
        self.costs.append(cost.clone())
        return cost

    def scores(self, iterations: int, horizon: int) -> torch.Tensor:
        stacked = torch.stack(self.costs)
        return stacked.view(iterations, horizon, *stacked.shape[1:]).amin(1)
