"""Epsilon-greedy exploration over the paper's discrete joint moves."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from tissuerl.frames import IMAGE, Frame
from tissuerl.planners import move_displacements, random_moves

__all__ = ["EpsilonGreedy", "linear_epsilon"]


def linear_epsilon(actions: int, *, start: float, end: float, budget: int) -> float:
    """Epsilon after ``actions`` actions: linear from ``start`` to ``end`` over ``budget``."""
    frac = min(max(actions, 0) / max(budget, 1), 1.0)
    return start + (end - start) * frac


class EpsilonGreedy:
    """With probability epsilon a uniformly random joint move, otherwise the planner's action.

    Epsilon falls linearly from ``eps_start`` to ``eps_end`` over ``budget`` actions, as a
    function of the number of actions taken (the paper's schedule). A random action is one of
    stop/left/right/up/down per arm (uniform, independent per arm, so uniform over the
    ``5**A`` joint moves) times ``step_px``.

    Written here rather than with torchrl's ``EGreedyModule``: that module (1) draws its coin
    from torch's global RNG, so a run could not be reproduced or resumed from our own
    generators; (2) replaces the action with ``spec.rand()``, uniform over the continuous
    ``Bounded`` pixel box rather than over the discrete moves (a ``Categorical`` joint-move key
    would need the planners to emit move indices and a mapping transform); and (3) wraps a
    policy that has already run, so the planner (thousands of candidates) would plan for every
    step even while epsilon is near 1. Here the planner only runs for the envs that exploit.

    Args:
        num_arms: number of wrists A.
        eps_start: epsilon at action 0.
        eps_end: epsilon from ``budget`` actions on.
        budget: actions over which epsilon falls.
        step_px: size of a random move, pixels (the frame's unit).
        seed: seed of the private generator.
        frame: the positions' frame, whose moves are drawn (a camera frame's seven).

    Examples:
        >>> eg = EpsilonGreedy(num_arms=2, budget=100, seed=0)
        >>> eg.epsilon(0), round(eg.epsilon(50), 3), eg.epsilon(500)
        (1.0, 0.55, 0.1)
        >>> eg.random_action(3).shape
        torch.Size([3, 2, 2])
    """

    def __init__(
        self,
        num_arms: int,
        *,
        eps_start: float = 1.0,
        eps_end: float = 0.1,
        budget: int = 5000,
        step_px: float = 5.0,
        seed: int | None = None,
        frame: Frame = IMAGE,
    ) -> None:
        self.num_arms = int(num_arms)
        self.frame = frame
        self.eps_start, self.eps_end, self.budget = float(eps_start), float(eps_end), int(budget)
        self.step_px = float(step_px)
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))

    def epsilon(self, actions: int) -> float:
        """Epsilon after ``actions`` actions taken."""
        return linear_epsilon(actions, start=self.eps_start, end=self.eps_end, budget=self.budget)

    def random_action(self, batch: int) -> torch.Tensor:
        """``batch`` random joint moves as wrist displacements, pixels ``[batch, A, 2]``."""
        moves = random_moves((batch, self.num_arms), generator=self.generator, frame=self.frame)
        return move_displacements(moves, self.step_px, self.frame)

    def act(
        self, observation: TensorDictBase, planner, actions: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The action for every env of ``observation`` (batch ``[]`` or ``[B]``).

        Returns:
            ``(action [*B, A, 2] pixels, explored [*B] bool)``.
        """
        batch_shape = observation.batch_size
        n = batch_shape.numel()
        eps = self.epsilon(actions)
        explored = torch.rand(n, generator=self.generator) < eps
        action = self.random_action(n)
        if not bool(explored.all()):
            greedy = observation.reshape(n)[~explored].clone()
            action[~explored] = planner(greedy)["action"].to(action)
        shape = (*batch_shape, self.num_arms, self.frame.dim)
        return action.reshape(shape), explored.reshape(batch_shape)

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
