"""Task costs as pure batched functions.

The environment's reward, its success test and every planner's cost call these functions,
so "error" means the same thing everywhere (mbrl-lib's ``termination_fns`` pattern).
"""

from __future__ import annotations

import torch

__all__ = ["SUCCESS_PX2", "is_success", "rms_px", "total_error"]

# The paper's stopping threshold on the total error, px²: the one default every task, loop and
# plot starts from (a task may set its own ``success_px2``).
SUCCESS_PX2 = 50.0


def total_error(tissue_px: torch.Tensor, target_px: torch.Tensor) -> torch.Tensor:
    """The paper's total error: sum over tissue points of the squared distance to the target.

    Args:
        tissue_px: tissue-point positions, pixels, shape ``[..., P, 2]``.
        target_px: desired positions, pixels, broadcastable to ``tissue_px``.

    Returns:
        Total error in px², shape ``[...]``.
    """
    return (tissue_px - target_px).pow(2).sum(dim=(-2, -1))


def rms_px(error_px2: torch.Tensor, num_points: int) -> torch.Tensor:
    """Root-mean-square distance per point, in pixels, from a total error in px²."""
    return (error_px2 / num_points).sqrt()


def is_success(error_px2: torch.Tensor, success_px2: float | torch.Tensor) -> torch.Tensor:
    """True where the total error is below the stopping threshold (the paper's 50 px²)."""
    return error_px2 < success_px2
