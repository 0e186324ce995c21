"""The paper's variable step size: large steps far from the target, small ones close to it."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["StepSchedule", "as_step_schedule"]


@dataclass(frozen=True)
class StepSchedule:
    """Step size in pixels as a function of the current total error in px².

    The step is ``steps_px[k]`` for the first ``k`` with ``error > thresholds_px2[k]``, and
    ``steps_px[-1]`` when the error is at or below every threshold. The defaults are the paper's
    simulation schedule: above 150 px² -> 5 px, above 70 up to 150 -> 2 px, 70 and below -> 1 px.
    The robot experiment switched between 8 and 4 px (its threshold is not stated; 150 px² is a
    reasonable choice): ``StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))``.

    Args:
        thresholds_px2: error thresholds in px², strictly decreasing (may be empty).
        steps_px: step sizes in pixels, one more than thresholds, all positive.

    Examples:
        >>> import torch
        >>> StepSchedule()(torch.tensor([400.0, 100.0, 20.0]))
        tensor([5., 2., 1.])
    """

    thresholds_px2: tuple[float, ...] = (150.0, 70.0)
    steps_px: tuple[float, ...] = (5.0, 2.0, 1.0)

    def __post_init__(self) -> None:
        if len(self.steps_px) != len(self.thresholds_px2) + 1:
            raise ValueError(
                f"StepSchedule needs one more step than thresholds, got {len(self.steps_px)} "
                f"steps for {len(self.thresholds_px2)} thresholds"
            )
        if any(a <= b for a, b in zip(self.thresholds_px2, self.thresholds_px2[1:], strict=False)):
            raise ValueError(f"thresholds_px2 must decrease strictly, got {self.thresholds_px2}")
        if any(s <= 0 for s in self.steps_px):
            raise ValueError(f"steps_px must be positive, got {self.steps_px}")

    def __call__(self, error_px2: torch.Tensor) -> torch.Tensor:
        """Step in pixels for each error, float32 tensor of ``error_px2``'s shape."""
        error_px2 = torch.as_tensor(error_px2, dtype=torch.float32)
        steps = torch.tensor(self.steps_px, dtype=torch.float32, device=error_px2.device)
        if not self.thresholds_px2:
            return steps[0].expand(error_px2.shape).clone()
        # Thresholds decrease; count those the error does not exceed = index into steps_px.
        thresholds = torch.tensor(self.thresholds_px2, dtype=torch.float32, device=error_px2.device)
        index = (error_px2.unsqueeze(-1) <= thresholds).sum(-1)
        return steps[index]


def as_step_schedule(step_px: float | StepSchedule) -> StepSchedule:
    """A schedule from a fixed step in pixels (or the schedule itself)."""
    if isinstance(step_px, StepSchedule):
        return step_px
    return StepSchedule(thresholds_px2=(), steps_px=(float(step_px),))
