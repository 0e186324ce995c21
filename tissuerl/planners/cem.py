"""Cross-entropy-method planners: categorical over the discrete moves, Gaussian over pixels."""

from __future__ import annotations

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.moves import MOVES
from tissuerl.planners.rollout import CostFn, StateCost
from tissuerl.planners.schedule import StepSchedule
from tissuerl.planners.shooting import ShootingPlanner

__all__ = ["CEM", "GaussianCEM"]


def _candidate_scores(costs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Best prefix cost of each candidate ``[B, N]`` and its prefix index ``[B, N]``."""
    score, h_index = costs.min(dim=0)  # first minimum: the shortest prefix on ties
    return score, h_index


def _check_cem(num_candidates: int, iterations: int, num_elites: int, smoothing: float) -> None:
    if not 1 <= num_elites <= num_candidates:
        raise ValueError(
            f"need 1 <= num_elites <= num_candidates, got {num_elites}, {num_candidates}"
        )
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if not 0.0 <= smoothing < 1.0:
        raise ValueError(
            f"smoothing (weight kept from the old distribution) must be in [0, 1): {smoothing}"
        )


def _elites(score: torch.Tensor, num_elites: int) -> torch.Tensor:
    """Indices ``[B, E]`` of the ``num_elites`` lowest scores per env."""
    return score.topk(num_elites, dim=1, largest=False).indices


def _keep_best(best, score, h_index, candidates):
    """The running best ``(cost [B], h [B], plan [B, ...])`` after one more iteration."""
    cost, cand = score.min(dim=1)
    envs = torch.arange(score.shape[0], device=score.device)
    h = h_index[envs, cand]
    plan = candidates(cand)
    if best is None:
        return cost, h, plan
    better = cost < best[0]
    return (
        torch.where(better, cost, best[0]),
        torch.where(better, h, best[1]),
        torch.where(better.view(-1, *([1] * (plan.dim() - 1))), plan, best[2]),
    )


class CEM(ShootingPlanner):
    """Categorical cross-entropy method over the paper's discrete moves.

    Keeps, per env, step and arm, a probability over the five moves (stop, left, right, up,
    down). Each iteration samples ``num_candidates`` move sequences, scores each by its best
    prefix cost (as :class:`RandomShooting` does), and moves the probabilities toward the
    move frequencies of the ``num_elites`` best: ``p <- smoothing * p + (1 - smoothing) * f``.
    With ``warm_start``, the next call starts from this call's probabilities shifted by one
    step (the last step uniform), mixed half with uniform so it can still change its mind, and
    the shifted previous best plan is one of the first iteration's candidates. The best
    (candidate, h*) seen in any iteration is returned, so more iterations never predict worse.

    Args:
        model: world model with ``velocity``.
        num_candidates: sequences sampled per iteration and env.
        horizon: H.
        iterations: CEM iterations per call.
        num_elites: elites per iteration.
        smoothing: weight kept from the previous distribution, in ``[0, 1)``.
        min_prob: floor on every move's probability after an update (keeps exploring).
        keep_elites: carry each iteration's elites into the next one's candidates (as iCEM
            does), so good sequences found early are not lost to sampling.
        warm_start: start from the shifted previous solution.
        step_px: step in pixels or a :class:`StepSchedule` (default: the paper's).
        workspace_px: ``[A, 2, 2]`` wrist bounds, or ``None``.
        cost_fn: task cost (default: total error, px²).
        seed: seed of the private generator.
        device: where candidates are evaluated.
        propagation: ``"mean"`` (the model, an ensemble's mean) or ``"members"`` (trajectory
            sampling over an ensemble's members, :class:`~tissuerl.planners.MemberRollout`).
        risk: with ``"members"``, weight of the members' disagreement (px²) in the cost.
        state_cost: a cost on predicted states added to ``cost_fn`` after every step
            (``(tissue_px, robot_px) -> cost``, e.g. :class:`~tissuerl.planners.OcclusionCost`).
        frame: the positions' frame and its moves (``None``: the model's, else the image's).

    Examples:
        >>> import torch
        >>> from tissuerl.models import TissueDynamics
        >>> planner = CEM(TissueDynamics(seed=0), num_candidates=200, iterations=3, seed=0)
        >>> action = planner.plan(torch.rand(1, 4, 2) * 300, torch.rand(1, 2, 2) * 300,
        ...                       torch.rand(1, 4, 2) * 300)
        >>> action.shape, planner.probs.shape
        (torch.Size([1, 2, 2]), torch.Size([1, 5, 2, 5]))
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        num_candidates: int = 1000,
        horizon: int = 5,
        iterations: int = 4,
        num_elites: int = 50,
        smoothing: float = 0.25,
        min_prob: float = 0.01,
        keep_elites: bool = True,
        warm_start: bool = True,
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
        self.min_prob = float(min_prob)
        self.keep_elites = bool(keep_elites)
        _check_cem(num_candidates, iterations, num_elites, smoothing)
        self.num_candidates = int(num_candidates)
        self.iterations = int(iterations)
        self.num_elites = int(num_elites)
        self.smoothing = float(smoothing)
        self.warm_start = bool(warm_start)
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
        self.probs: torch.Tensor | None = None
        self.last_moves: torch.Tensor | None = None
        self._prev_moves: torch.Tensor | None = None

    def reset(self) -> None:
        self.probs = None
        self._prev_moves = None

    def _initial_probs(self, batch: int, num_arms: int) -> torch.Tensor:
        m = self.frame.num_moves
        shape = (batch, self.horizon, num_arms, m)
        uniform = torch.full(shape, 1.0 / m, device=self.device)
        if not self.warm_start or self.probs is None or self.probs.shape != shape:
            return uniform
        shifted = torch.cat([self.probs[:, 1:], uniform[:, :1]], dim=1)
        return 0.5 * shifted + 0.5 * uniform

    def _sample(self, probs: torch.Tensor, n: int) -> torch.Tensor:
        """Move indices ``[H, A, B, N]`` by inverse CDF (one uniform draw per move)."""
        batch, horizon, num_arms, _ = probs.shape
        cdf = probs.cumsum(-1).permute(1, 2, 0, 3)[..., None, :-1]  # [H, A, B, 1, 4]
        u = torch.rand(
            (horizon, num_arms, batch, n, 1), generator=self.generator, device=self.device
        )
        return (u >= cdf).sum(-1)

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        with torch.inference_mode():
            batch, num_arms = robot_px.shape[0], robot_px.shape[-2]
            step = self.step_sizes(tissue_px, target_px)
            probs = self._initial_probs(batch, num_arms)
            unit = (MOVES if self.frame is IMAGE else self.frame.move_table()).to(self.device)
            dim = self.frame.dim
            best = None
            elite_moves = None
            for it in range(self.iterations):
                moves = self._sample(probs, self.num_candidates)  # [H, A, B, N]
                if elite_moves is not None and self.keep_elites:
                    moves[..., -self.num_elites :] = elite_moves
                if (
                    it == 0
                    and self.warm_start
                    and self._prev_moves is not None
                    and self._prev_moves.shape[0] == batch
                ):
                    prev = torch.cat(
                        [self._prev_moves[:, 1:], torch.zeros_like(self._prev_moves[:, :1])], 1
                    )
                    moves[..., 0] = prev.permute(1, 2, 0)
                disp = unit[moves] * step.view(1, 1, batch, 1, 1)  # [H, A, B, N, D]
                disp = disp.permute(1, 4, 0, 2, 3).reshape(dim * num_arms, self.horizon, batch, -1)
                costs = self.rollout.prefix_costs(
                    tissue_px, robot_px, target_px, disp, max_step_px=float(step.max())
                )
                score, h_index = _candidate_scores(costs)
                envs = torch.arange(batch, device=self.device)
                best = _keep_best(
                    best, score, h_index, lambda c, m=moves, e=envs: m[:, :, e, c].permute(2, 0, 1)
                )
                elite = _elites(score, self.num_elites)  # [B, E]
                elite_moves = moves.gather(
                    3, elite.reshape(1, 1, batch, -1).expand(self.horizon, num_arms, batch, -1)
                )
                one_hot = torch.nn.functional.one_hot(elite_moves, self.frame.num_moves)
                freq = one_hot.float().mean(3)  # [H, A, B, M]
                freq = freq.permute(2, 0, 1, 3)
                probs = self.smoothing * probs + (1.0 - self.smoothing) * freq
                probs = probs.clamp_min(self.min_prob)
                probs = probs / probs.sum(-1, keepdim=True)
            cost, h, moves = best  # moves [B, H, A]
            self.probs = probs
            self._prev_moves = moves
            plan = unit[moves] * step.view(batch, 1, 1, 1)
            self._record(plan=plan, horizon=h + 1, cost=cost)
            self.last_moves = self._unflatten(moves)
            return plan[:, 0].clone()


class GaussianCEM(ShootingPlanner):
    """Gaussian cross-entropy method over the continuous ``[A, 2]`` pixel action.

    Per env, step and coordinate a mean and a standard deviation (pixels); samples are
    clipped to ``[-max_step_px, max_step_px]`` (the env's action bounds). Scoring by best
    prefix, elites, smoothing, the warm start (shifted mean, fresh spread, previous plan as a
    candidate) and the running best are as in :class:`CEM`.

    Args:
        model: world model with ``velocity``.
        num_candidates: sequences sampled per iteration and env.
        horizon: H.
        iterations: CEM iterations per call.
        num_elites: elites per iteration, >= 2 (their spread is the next iteration's).
        smoothing: weight kept from the previous mean and spread, in ``[0, 1)``.
        max_step_px: per-coordinate action bound in pixels (the env's ``max_step_px``).
        init_std_px: initial spread in pixels (default ``max_step_px / 2``).
        min_std_px: floor on the spread.
        warm_start: start from the shifted previous solution.
        workspace_px: ``[A, 2, 2]`` wrist bounds, or ``None``.
        cost_fn: task cost (default: total error, px²).
        seed: seed of the private generator.
        device: where candidates are evaluated.
        propagation: ``"mean"`` (the model, an ensemble's mean) or ``"members"`` (trajectory
            sampling over an ensemble's members, :class:`~tissuerl.planners.MemberRollout`).
        risk: with ``"members"``, weight of the members' disagreement (px²) in the cost.
        state_cost: a cost on predicted states added to ``cost_fn`` after every step
            (``(tissue_px, robot_px) -> cost``, e.g. :class:`~tissuerl.planners.OcclusionCost`).
        frame: the positions' frame and its moves (``None``: the model's, else the image's).

    Examples:
        >>> import torch
        >>> from tissuerl.models import TissueDynamics
        >>> planner = GaussianCEM(TissueDynamics(seed=0), num_candidates=200, seed=0)
        >>> planner.plan(torch.rand(2, 4, 2) * 300, torch.rand(2, 2, 2) * 300,
        ...              torch.rand(2, 4, 2) * 300).shape
        torch.Size([2, 2, 2])
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        num_candidates: int = 1000,
        horizon: int = 5,
        iterations: int = 4,
        num_elites: int = 50,
        smoothing: float = 0.25,
        max_step_px: float = 10.0,
        init_std_px: float | None = None,
        min_std_px: float = 0.05,
        warm_start: bool = True,
        workspace_px: torch.Tensor | None = None,
        cost_fn: CostFn = total_error,
        seed: int | None = None,
        device: torch.device | str | None = None,
        propagation: str = "mean",
        risk: float = 0.0,
        state_cost: StateCost | None = None,
        frame: Frame | None = None,
    ) -> None:
        if max_step_px <= 0:
            raise ValueError(f"max_step_px must be positive, got {max_step_px}")
        self.max_step_px = float(max_step_px)
        self.init_std_px = float(init_std_px) if init_std_px is not None else self.max_step_px / 2
        self.min_std_px = float(min_std_px)
        _check_cem(num_candidates, iterations, num_elites, smoothing)
        if num_elites < 2:
            raise ValueError(
                f"GaussianCEM estimates its spread from the elites: need num_elites >= 2, "
                f"got {num_elites}"
            )
        self.num_candidates = int(num_candidates)
        self.iterations = int(iterations)
        self.num_elites = int(num_elites)
        self.smoothing = float(smoothing)
        self.warm_start = bool(warm_start)
        super().__init__(
            model,
            horizon=horizon,
            step_px=self.max_step_px,
            workspace_px=workspace_px,
            cost_fn=cost_fn,
            seed=seed,
            device=device,
            propagation=propagation,
            risk=risk,
            state_cost=state_cost,
            frame=frame,
        )
        self.mean: torch.Tensor | None = None
        self.std: torch.Tensor | None = None

    def reset(self) -> None:
        self.mean = None
        self.std = None
        self.last_plan = None

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        with torch.inference_mode():
            batch, num_arms = robot_px.shape[0], robot_px.shape[-2]
            rows, horizon, n = self.frame.dim * num_arms, self.horizon, self.num_candidates
            shape = (rows, horizon, batch, 1)
            mean = torch.zeros(shape, device=self.device)
            prev = None
            if self.warm_start and self.mean is not None and self.mean.shape == shape:
                mean = torch.cat([self.mean[:, 1:], torch.zeros_like(self.mean[:, :1])], 1)
                prev = mean[..., 0]
            std = torch.full(shape, self.init_std_px, device=self.device)
            bound = self.max_step_px
            best = None
            for it in range(self.iterations):
                noise = torch.randn(
                    (rows, horizon, batch, n), generator=self.generator, device=self.device
                )
                disp = (mean + std * noise).clamp_(-bound, bound)
                if it == 0 and prev is not None:
                    disp[..., 0] = prev
                costs = self.rollout.prefix_costs(
                    tissue_px, robot_px, target_px, disp, max_step_px=bound
                )
                score, h_index = _candidate_scores(costs)
                envs = torch.arange(batch, device=self.device)
                best = _keep_best(
                    best, score, h_index, lambda c, d=disp, e=envs: d[:, :, e, c].permute(2, 1, 0)
                )
                elite = _elites(score, self.num_elites)  # [B, E]
                elite_disp = disp.gather(
                    3, elite.reshape(1, 1, batch, -1).expand(rows, horizon, batch, -1)
                )
                mean = self.smoothing * mean + (1 - self.smoothing) * elite_disp.mean(
                    3, keepdim=True
                )
                std = self.smoothing * std + (1 - self.smoothing) * elite_disp.std(3, keepdim=True)
                std = std.clamp_min(self.min_std_px)
            cost, h, flat_plan = best  # flat_plan [B, H, 2A]
            self.std = std
            # Keep the best plan (not the elite mean) as the warm start's centre.
            self.mean = flat_plan.permute(2, 1, 0).unsqueeze(-1).contiguous()
            plan = flat_plan.reshape(batch, horizon, num_arms, self.frame.dim)
            self._record(plan=plan, horizon=h + 1, cost=cost)
            return plan[:, 0].clone()
