"""Trajectory sampling over an ensemble's members, with a risk term on their disagreement.

PETS (Chua et al., 2018) propagates each candidate plan through the members of a
bootstrapped ensemble rather than through their mean, so a plan is judged by the spread of its
outcomes, not by one averaged guess. :class:`MemberRollout` does this with one particle per
member ("TS-infinity" with ``P = K``: member ``k``'s tissue follows member ``k``'s own
predictions for the whole horizon) and scores every prefix as

    cost_h = mean_k c(T_k,h) + risk * D_h,    D_h = mean_k sum_p |T_k,h,p - mean_j T_j,h,p|²

``c`` is the task cost (the total error, px²) and ``D_h`` the members' disagreement about where
the tissue will be after ``h`` steps, in px² like the cost. ``risk = 0`` is the expected cost;
``risk > 0`` avoids plans whose outcome the members disagree on; ``risk < 0`` seeks them
(exploration: the data that would settle the disagreement). With the total error,
``mean_k c = |mean_k T - target|² + D``: the expected cost already holds ``D`` once.
"""

from __future__ import annotations

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.planners.rollout import CandidateRollout, CostFn, StateCost

__all__ = ["MemberRollout", "members_of"]


def members_of(model: nn.Module) -> list[nn.Module]:
    """The members of an ensemble (a model with a ``members`` list of >= 2 models).

    Raises:
        ValueError: ``model`` is not an ensemble.
    """
    members = list(getattr(model, "members", ()))
    if len(members) < 2:
        raise ValueError(
            f"trajectory sampling over members needs an ensemble with >= 2 members "
            f"(tissuerl.models.TissueDynamicsEnsemble), got {type(model).__name__}"
        )
    return members


class MemberRollout:
    """Prefix costs of candidate plans, each propagated by every member of an ensemble.

    A drop-in for :class:`~tissuerl.planners.rollout.CandidateRollout` (same
    :meth:`prefix_costs`), so every shooting planner can use it. Wrists are shared by the
    members and clamped to the workspace as there; each member runs the fast path of its own
    ``fused_layers`` (or its ``velocity``, step by step), one member after another in the same
    kept buffers, so the cost is K single-model rollouts, plus, when ``risk`` is not 0, one
    running sum of the members' predictions per step.

    Args:
        model: an ensemble (``members``: >= 2 models with ``velocity``).
        cost_fn: the task cost, by default the total error (px²).
        workspace_px: ``[A, 2, 2]`` (or ``[B, A, 2, 2]``) wrist bounds, or ``None``.
        risk: weight of the disagreement ``D_h`` in the cost (see the module docstring).
        state_cost: a cost on each member's predicted state, added to its task cost (so the
            expected cost holds its mean over members); ``None``: none.

    Examples:
        >>> import torch
        >>> from tissuerl.models import TissueDynamicsEnsemble
        >>> rollout = MemberRollout(TissueDynamicsEnsemble(3, seed=0), risk=1.0)
        >>> disp = torch.randn(4, 5, 1, 100)  # [2A, H, B, N]
        >>> rollout.prefix_costs(torch.rand(1, 4, 2) * 300, torch.rand(1, 2, 2) * 300,
        ...                      torch.rand(1, 4, 2) * 300, disp).shape
        torch.Size([5, 1, 100])
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        cost_fn: CostFn = total_error,
        workspace_px: torch.Tensor | None = None,
        risk: float = 0.0,
        state_cost: StateCost | None = None,
    ) -> None:
        self.model = model
        self.cost_fn = cost_fn
        self.risk = float(risk)
        self.state_cost = state_cost
        shared: dict = {}  # one set of fast-path buffers: members run one after another
        self.members = [
            CandidateRollout(
                m, cost_fn=cost_fn, workspace_px=workspace_px, buffers=shared, state_cost=state_cost
            )
            for m in members_of(model)
        ]
        self._kept: dict[str, torch.Tensor] = {}

    def _buffer(self, name: str, shape: tuple[int, ...], device) -> torch.Tensor:
        buf = self._kept.get(name)
        if buf is None or buf.shape != shape or buf.device != device:
            buf = self._kept[name] = torch.empty(shape, device=device)
        return buf

    def prefix_costs(
        self,
        tissue_px: torch.Tensor,
        robot_px: torch.Tensor,
        target_px: torch.Tensor,
        displacement: torch.Tensor,
        *,
        max_step_px: float | None = None,
        step_px: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Risk-weighted expected cost after each prefix of each candidate, ``[H, B, N]``.

        Arguments as :meth:`CandidateRollout.prefix_costs`. (The result is a kept buffer that
        the next call overwrites.)
        """
        _, horizon, batch, n = displacement.shape
        s, k = tissue_px.shape[-2] * tissue_px.shape[-1], len(self.members)
        device = displacement.device
        mean = self._buffer("mean", (horizon, batch, n), device)
        spread = self.risk != 0.0
        if spread:
            total = self._buffer("sum", (horizon, s, batch * n), device)  # sum_k E_k,h
            # mean_k c = mean_k |E_k|²: nothing more (a state cost adds to c, not to D)
            plain = self.cost_fn is total_error and self.state_cost is None
            if not plain:
                squares = self._buffer("squares", (horizon, batch * n), device)
        with torch.inference_mode():
            for i, rollout in enumerate(self.members):
                hook = None
                if spread:

                    def hook(h, error, first=i == 0):
                        if first:
                            total[h].copy_(error)
                        else:
                            total[h].add_(error)
                        if not plain:
                            sq = error.square().sum(0)
                            squares[h].copy_(sq) if first else squares[h].add_(sq)

                cost = rollout.prefix_costs(
                    tissue_px,
                    robot_px,
                    target_px,
                    displacement,
                    max_step_px=max_step_px,
                    step_px=step_px,
                    on_step=hook,
                )
                mean.copy_(cost) if i == 0 else mean.add_(cost)
            mean.div_(k)
            if not spread:
                return mean
            # D = mean_k |E_k|² - |mean_k E_k|² = mean_k |E_k|² - |sum_k E_k|² / K²
            centre = total.square_().sum(1).view(horizon, batch, n).div_(k * k)
            if plain:  # mean_k |E_k|² is the expected cost itself
                return mean.add_(mean - centre, alpha=self.risk)
            disagreement = squares.view(horizon, batch, n).div_(k).sub_(centre)
            return mean.add_(disagreement, alpha=self.risk)
