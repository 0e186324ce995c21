"""The paper's MPC: random shooting over discrete wrist moves, with the best prefix length."""

from __future__ import annotations

import sys

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.planners.moves import (
    MOVES,
    decode_joint_moves,
    joint_move_table,
)
from tissuerl.planners.rollout import CostFn, best_prefix
from tissuerl.planners.schedule import StepSchedule
from tissuerl.planners.shooting import ShootingPlanner

__all__ = ["RandomShooting"]


class RandomShooting(ShootingPlanner):
    """Random shooting MPC over the paper's discrete moves, choosing the prefix length h*.

    Each call samples ``num_candidates`` sequences of joint moves (one of stop, left, right,
    up, down per arm and step, uniformly) over ``horizon`` steps, times the step from
    ``step_px`` (a fixed step or the paper's error-dependent :class:`StepSchedule`). Wrists
    are propagated by the moves and clamped to ``workspace_px`` (as the env clips commands), the
    world model predicts the tissue, and the cost is evaluated after every prefix
    ``h = 1..H``; the best (candidate, h*) pair over all of them wins and its first move is
    returned. ``last_plan`` ``[..., H, A, 2]`` (pixels), ``last_moves`` ``[..., H, A]``,
    ``last_horizon`` (h*, ``1..H``) and ``last_cost`` (predicted px²) keep the decision.

    Args:
        model: world model with ``velocity`` (e.g. :class:`~tissuerl.models.TissueDynamics`).
        num_candidates: sequences per env per call (paper: 5,000 in simulation, 10,000 robot).
        horizon: H (paper: 5 in simulation, 12 robot).
        step_px: step in pixels, or a :class:`StepSchedule` (default: the paper's 5/2/1 px).
        workspace_px: ``[A, 2, 2]`` per-arm ``[[u_min, v_min], [u_max, v_max]]``
            (``env.workspace_px``); ``None`` leaves the wrists unbounded.
        cost_fn: ``(tissue_px, target_px) -> cost``, default the env's total error in px².
        seed: seed of the planner's private generator (same seed, same plans).
        device: where candidates are evaluated.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tissuerl.models import TissueDynamics
        >>> planner = RandomShooting(TissueDynamics(seed=0), num_candidates=1000, seed=0)
        >>> td = TensorDict(tissue_px=torch.rand(4, 2) * 300, robot_px=torch.rand(2, 2) * 300,
        ...                 target_px=torch.rand(4, 2) * 300)
        >>> planner(td)["action"].shape, planner.last_plan.shape
        (torch.Size([2, 2]), torch.Size([5, 2, 2]))
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        num_candidates: int = 5000,
        horizon: int = 5,
        step_px: float | StepSchedule | None = None,
        workspace_px: torch.Tensor | None = None,
        cost_fn: CostFn = total_error,
        seed: int | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        if num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {num_candidates}")
        self.num_candidates = int(num_candidates)
        super().__init__(
            model,
            horizon=horizon,
            step_px=step_px,
            workspace_px=workspace_px,
            cost_fn=cost_fn,
            seed=seed,
            device=device,
        )
        self.last_moves: torch.Tensor | None = None
        self._table: torch.Tensor | None = None
        self._disp: torch.Tensor | None = None

    def _joint_table(self, num_arms: int) -> torch.Tensor:
        """Unit displacement rows of every joint move, ``[2A, 5**A]``."""
        if (
            self._table is None
            or self._table.shape[0] != 2 * num_arms
            or self._table.device != self.device
        ):
            table = joint_move_table(num_arms, self.device)
            self._table = table.reshape(table.shape[0], -1).T.contiguous()
        return self._table

    def _sample_joint(self, count: int, num_joint: int) -> torch.Tensor:
        """``count`` uniform joint-move indices in ``[0, num_joint)``."""
        if num_joint > 256 or sys.byteorder != "little":
            return torch.randint(
                0, num_joint, (count,), generator=self.generator, device=self.device
            )
        # torch.randint costs ~10 ns a draw here; one 64-bit draw gives three 16-bit chunks,
        # mapped to [0, K) by multiply-shift (bias below K / 2**16, < 0.4% for K <= 256).
        words = (count + 2) // 3
        raw = torch.empty(words, dtype=torch.int64, device=self.device).random_(
            generator=self.generator
        )
        chunks = raw.view(torch.int16).view(words, 4)[:, :3].reshape(-1)[:count]
        idx = chunks.to(torch.int32).bitwise_and_(0xFFFF)
        return idx.mul_(num_joint).bitwise_right_shift_(16)

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        with torch.inference_mode():
            batch, num_arms = robot_px.shape[0], robot_px.shape[-2]
            horizon, n = self.horizon, self.num_candidates
            step = self.step_sizes(tissue_px, target_px)
            table = self._joint_table(num_arms)
            k = table.shape[1]
            joint = self._sample_joint(horizon * batch * n, k)
            # Scale the tiny table per env instead of the big displacement tensor, and gather
            # into a kept buffer: fresh megabyte outputs cost page faults at this budget.
            scaled = (table[:, None, :] * step.view(1, batch, 1)).reshape(2 * num_arms, batch * k)
            index = joint
            if batch > 1:
                offset = torch.arange(batch, device=self.device, dtype=joint.dtype) * k
                index = (joint.view(horizon, batch, n) + offset.view(1, batch, 1)).view(-1)
            shape = (2 * num_arms, horizon * batch * n)
            if self._disp is None or self._disp.shape != shape or self._disp.device != self.device:
                self._disp = torch.empty(shape, device=self.device)
            torch.index_select(scaled, 1, index, out=self._disp)
            disp = self._disp.view(2 * num_arms, horizon, batch, n)
            costs = self.rollout.prefix_costs(
                tissue_px, robot_px, target_px, disp, max_step_px=float(step.max())
            )
            h_index, cand, cost = best_prefix(costs)
            envs = torch.arange(batch, device=self.device)
            best_joint = joint.view(horizon, batch, n)[:, envs, cand].T  # [B, H]
            moves = decode_joint_moves(best_joint, num_arms)  # [B, H, A]
            plan = MOVES.to(self.device)[moves] * step.view(batch, 1, 1, 1)
            self._record(plan=plan, horizon=h_index + 1, cost=cost)
            self.last_moves = self._unflatten(moves)
            return plan[:, 0].clone()
