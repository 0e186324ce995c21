"""The paper's MPC: random shooting over discrete wrist moves, with the best prefix length."""

from __future__ import annotations

import math

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.moves import MOVES
from tissuerl.planners.rollout import CostFn, StateCost, best_prefix
from tissuerl.planners.schedule import StepSchedule
from tissuerl.planners.shooting import ShootingPlanner

__all__ = ["RandomShooting"]

#: Moves per 31-bit random draw (see ``RandomShooting._sample_moves``): base-5 or base-7
#: digits, whose last one deviates from uniform by < 7**6 / 2**31 (< 6e-5).
_DIGITS = 6
#: The sampler's move ``c + 2`` -> index in :data:`~tissuerl.planners.moves.MOVES`
#: (left, up, stop, down, right).
_ORDER = torch.tensor([1, 3, 0, 4, 2])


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
        propagation: ``"mean"`` (the model, an ensemble's mean) or ``"members"`` (trajectory
            sampling over an ensemble's members, :class:`~tissuerl.planners.MemberRollout`).
        risk: with ``"members"``, weight of the members' disagreement (px²) in the cost.
        state_cost: a cost on predicted states added to ``cost_fn`` after every step
            (``(tissue_px, robot_px) -> cost``, e.g. :class:`~tissuerl.planners.OcclusionCost`).
        frame: the positions' frame and its moves (``None``: the model's, else the image's).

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
        propagation: str = "mean",
        risk: float = 0.0,
        state_cost: StateCost | None = None,
        frame: Frame | None = None,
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
            propagation=propagation,
            risk=risk,
            state_cost=state_cost,
            frame=frame,
        )
        self.last_moves: torch.Tensor | None = None
        self._digits: tuple[torch.Tensor, torch.Tensor] | None = None
        self._on_device: tuple[torch.Tensor, torch.Tensor] | None = None
        self._bufs: dict[str, torch.Tensor] = {}

    def _kept(self, name: str, shape: tuple[int, ...], dtype=torch.float32) -> torch.Tensor:
        """A buffer kept between calls: fresh megabyte tensors cost page faults here."""
        buf = self._bufs.get(name)
        if buf is None or buf.shape != shape or buf.device != self.device:
            buf = self._bufs[name] = torch.empty(shape, dtype=dtype, device=self.device)
        return buf

    def _sample_moves(self, shape: tuple[int, ...]) -> torch.Tensor:
        """Uniform moves as ``c = -k..k`` for ``2k + 1`` moves (float32 ``shape``): in the
        image frame in the sampler's ``_ORDER``, in another frame move ``c + k``."""
        count = math.prod(shape)
        words = -(-count // _DIGITS)
        # Random bits are the cost here (~6 ns per 32-bit draw), so each 31-bit draw gives
        # _DIGITS moves: the base-5 digits of u = draw / 2**31, digit_k = F_(k+1) - 5 F_k with
        # F_k = floor(u 5**k), exact in float64. Adding integer offsets o_k (o_(k+1) = 5 o_k - 2)
        # inside the floor yields c = digit - 2 directly. The last digit deviates from uniform
        # by < 5**_DIGITS / 2**31 (< 1e-5); torch.randint would spend 64 bits on every move.
        raw = self._kept("raw", (words,), torch.int32).random_(generator=self.generator)
        scale, offset = self._digit_constants()
        wide = self._kept("wide", (words,), torch.float64).copy_(raw)
        floors = self._kept("floors", (_DIGITS + 1, words), torch.float64)
        torch.mul(scale, wide, out=floors).add_(offset).floor_()  # (addcmul: ~2x slower)
        small = self._kept("floors32", (_DIGITS + 1, words)).copy_(floors)  # |F| < 2**24: exact
        moves = self._kept("moves", (_DIGITS, words))
        torch.add(small[1:], small[:-1], alpha=-float(self.frame.num_moves), out=moves)
        return moves.view(-1)[:count].view(shape)

    def _tables(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The sampler's move ``c + k`` -> move index, and the moves' table, on the device."""
        if self._on_device is None or self._on_device[0].device != self.device:
            if self.frame is IMAGE:
                order, table = _ORDER, MOVES
            else:
                order, table = torch.arange(self.frame.num_moves), self.frame.move_table()
            self._on_device = (order.to(self.device), table.to(self.device))
        return self._on_device

    def _digit_constants(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``M**k / 2**31`` and the offsets ``o_k`` for ``M`` moves, each ``[_DIGITS + 1, 1]``
        float64."""
        if self._digits is None or self._digits[0].device != self.device:
            base, half = self.frame.num_moves, self.frame.num_moves // 2
            if base % 2 == 0:
                raise ValueError(f"RandomShooting needs an odd number of moves, got {base}")
            k = torch.arange(_DIGITS + 1, dtype=torch.float64)
            offset = torch.zeros(_DIGITS + 1, dtype=torch.float64)
            for i in range(1, _DIGITS + 1):
                offset[i] = base * offset[i - 1] - half
            scale = float(base) ** k * 2.0**-31
            self._digits = (scale[:, None].to(self.device), offset[:, None].to(self.device))
        return self._digits

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        with torch.inference_mode():
            batch, num_arms = robot_px.shape[0], robot_px.shape[-2]
            horizon, n = self.horizon, self.num_candidates
            step = self.step_sizes(tissue_px, target_px)
            moves = self._sample_moves((num_arms, horizon, batch, n))
            order, unit = self._tables()
            dim, half = self.frame.dim, self.frame.num_moves // 2
            disp = self._kept("disp", (num_arms, dim, horizon, batch, n))
            if self.frame is IMAGE:
                # Unit displacements straight from c (a table lookup costs more than all of
                # this): du = trunc(c / 2), dv = c - 2 du give left, up, stop, down, right for
                # c = -2..2; the rollout scales them by the step.
                torch.mul(moves, 0.5, out=disp[:, 0]).trunc_()
                torch.add(moves, disp[:, 0], alpha=-2.0, out=disp[:, 1])
            else:
                disp.copy_(unit[order[(moves + half).long()]].permute(0, 4, 1, 2, 3))
            costs = self.rollout.prefix_costs(
                tissue_px,
                robot_px,
                target_px,
                disp.view(dim * num_arms, horizon, batch, n),
                max_step_px=float(step.max()),
                step_px=step,
            )
            h_index, cand, cost = best_prefix(costs)
            envs = torch.arange(batch, device=self.device)
            best = moves[:, :, envs, cand].permute(2, 1, 0)  # [B, H, A], c = -k..k
            chosen = order[(best + half).long()]  # move indices in the frame's order
            plan = unit[chosen] * step.view(batch, 1, 1, 1)
            self._record(plan=plan, horizon=h_index + 1, cost=cost)
            self.last_moves = self._unflatten(chosen)
            return plan[:, 0].clone()
