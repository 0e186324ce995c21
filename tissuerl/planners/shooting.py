"""Shared base of the sampling-based MPC planners."""

from __future__ import annotations

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.base import Planner
from tissuerl.planners.members import MemberRollout, members_of
from tissuerl.planners.rollout import CandidateRollout, CostFn, StateCost
from tissuerl.planners.schedule import StepSchedule, as_step_schedule

__all__ = ["PROPAGATIONS", "ShootingPlanner", "make_generator"]

#: How candidates are predicted: ``"mean"`` by the model (an ensemble's mean as one model),
#: ``"members"`` by every member of an ensemble (trajectory sampling, :class:`MemberRollout`).
PROPAGATIONS = ("mean", "members")


def make_generator(seed: int | None, device: torch.device) -> torch.Generator:
    """A private generator on ``device``, seeded (or from fresh entropy when ``seed`` is None)."""
    generator = torch.Generator(device=device)
    if seed is None:
        generator.seed()
    else:
        generator.manual_seed(int(seed))
    return generator


class ShootingPlanner(Planner):
    """Base of the sampling planners: world model, candidate rollout, generator, step size.

    Subclasses (:class:`RandomShooting`, :class:`CEM`, :class:`GaussianCEM`) implement
    ``plan`` by sampling candidate displacements ``[D A, H, B, N]`` (``D`` coordinates per
    position: 2 in the image frame) and scoring them with
    ``self.rollout.prefix_costs``; this class keeps the device, the seed and the workspace in
    one place, and rebuilds its buffers and generator when moved with ``.to(device)``.

    Args:
        model: world model with ``velocity`` (``fused_layers`` for the fast path).
        horizon: H, steps per candidate.
        step_px: fixed step in pixels or a :class:`StepSchedule` (``None``: the paper's).
        workspace_px: ``[A, 2, 2]`` wrist bounds, or ``None``.
        cost_fn: task cost.
        seed: seed of the private generator.
        device: where candidates are evaluated.
        propagation: one of :data:`PROPAGATIONS`; ``"members"`` needs an ensemble.
        risk: with ``"members"``, the weight of the members' disagreement in the cost
            (> 0 averse, < 0 seeking; :mod:`tissuerl.planners.members`).
        state_cost: a cost on predicted states added to the task cost after every step, or
            ``None`` (:data:`~tissuerl.planners.rollout.StateCost`).
        frame: the positions' frame (``None``: the model's ``frame``, else image pixels).

    Raises:
        ValueError: an unknown propagation, ``"members"`` without an ensemble, or a risk
            without ``"members"`` (the mean alone has no disagreement to weigh).
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        horizon: int,
        step_px: float | StepSchedule | None,
        workspace_px: torch.Tensor | None,
        cost_fn: CostFn,
        seed: int | None,
        device: torch.device | str | None,
        propagation: str = "mean",
        risk: float = 0.0,
        state_cost: StateCost | None = None,
        frame: Frame | None = None,
    ) -> None:
        super().__init__(device=device, frame=frame or getattr(model, "frame", IMAGE))
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if propagation not in PROPAGATIONS:
            raise ValueError(f"propagation must be one of {PROPAGATIONS}, got {propagation!r}")
        if propagation == "members":
            members_of(model)  # raises for a single model
        elif risk != 0.0:
            raise ValueError(
                f"risk={risk} needs propagation='members': the mean has no disagreement"
            )
        self.propagation, self.risk = propagation, float(risk)
        self.model = model.to(self.device)
        self.horizon = int(horizon)
        if step_px is None and self.frame is not IMAGE:
            raise ValueError(
                f"{type(self).__name__}: the paper's step schedule is in pixels; in the "
                f"{self.frame.name} frame pass step_px in {self.frame.unit} (a task's own: "
                "env.task_spec.step_schedule)"
            )
        self.step_schedule = as_step_schedule(StepSchedule() if step_px is None else step_px)
        self.workspace_px = None if workspace_px is None else torch.as_tensor(workspace_px)
        self.cost_fn = cost_fn
        self.state_cost = state_cost
        self.seed = seed
        self._fixed: tuple | None = None
        self._make_runtime()

    def _make_runtime(self) -> None:
        ws = None if self.workspace_px is None else self.workspace_px.to(self.device, torch.float32)
        if self.propagation == "members":
            self.rollout = MemberRollout(
                self.model,
                cost_fn=self.cost_fn,
                workspace_px=ws,
                risk=self.risk,
                state_cost=self.state_cost,
            )
        else:
            self.rollout = CandidateRollout(
                self.model, cost_fn=self.cost_fn, workspace_px=ws, state_cost=self.state_cost
            )
        self.generator = make_generator(self.seed, self.device)

    def to(self, *args, **kwargs):
        device = torch._C._nn._parse_to(*args, **kwargs)[0]
        out = super().to(*args, **kwargs)
        if device is not None and torch.device(device) != self.device:
            self.device = torch.device(device)
            self._make_runtime()  # buffers and the generator live on one device
            self.reset()
        return out

    def manual_seed(self, seed: int) -> None:
        """Reseeds the planner's generator (and forgets warm starts)."""
        self.seed = int(seed)
        self.generator = make_generator(self.seed, self.device)
        self.reset()

    def step_sizes(self, tissue_px: torch.Tensor, target_px: torch.Tensor) -> torch.Tensor:
        """Step in pixels for each env from its current error, ``[B]``."""
        schedule = self.step_schedule
        if schedule.thresholds_px2:
            return schedule(total_error(tissue_px, target_px))
        # A fixed step needs no error (this runs every period): keep the tensor.
        key = (schedule.steps_px[0], tissue_px.shape[0], self.device)
        if self._fixed is None or self._fixed[0] != key:
            self._fixed = (key, torch.full(key[1:2], key[0], device=self.device))
        return self._fixed[1]
