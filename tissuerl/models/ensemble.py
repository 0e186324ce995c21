"""An ensemble of tissue-dynamics models: a mean prediction and a spread."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from tissuerl.frames import IMAGE, Frame
from tissuerl.models.dynamics import FusedLayers, TissueDynamics, read_inputs

__all__ = ["TissueDynamicsEnsemble"]


class TissueDynamicsEnsemble(TensorDictModuleBase):
    """K independently initialised :class:`TissueDynamics`; mean and spread of their velocities.

    Members are kept in a ``ModuleList`` rather than tensordict's vmapped ``EnsembleModule``:
    each member has its own normalisers and is trained on its own minibatches (bootstrap-like
    diversity), and each can be taken out and used as a plain :class:`TissueDynamics`.

    As a TensorDict module it writes the mean next tissue positions to ``out_key`` and their
    standard deviation over members to ``out_key`` + ``"_std"``
    (e.g. ``("next", "tissue_px_std")``).
    Planners see the mean through :meth:`velocity` and :meth:`fused_layers`.

    Args:
        num_models: ensemble size K (>= 2).
        num_points: number of tissue points P.
        num_arms: number of wrists A.
        hidden_sizes: hidden widths of every member.
        activation: ``"relu"`` or ``"tanh"``.
        seed: member k is initialised with ``seed + k`` (``None``: fresh entropy).
        device: where parameters live.
        out_key: where the mean next tissue positions go (default ``("next",
            frame.tissue_key)``).
        frame: the frame of the positions (default: image pixels).
        min_input_scale: every member's floors on its input scales
            (:class:`~tissuerl.models.TissueDynamics`).

    Examples:
        >>> import torch
        >>> ens = TissueDynamicsEnsemble(num_models=5, seed=0)
        >>> mean, std = ens.velocity_stats(
        ...     torch.zeros(7, 4, 2), torch.zeros(7, 2, 2), torch.ones(7, 2, 2)
        ... )
        >>> mean.shape, std.shape
        (torch.Size([7, 4, 2]), torch.Size([7, 4, 2]))
    """

    def __init__(
        self,
        num_models: int = 5,
        num_points: int = 4,
        num_arms: int = 2,
        *,
        hidden_sizes: Sequence[int] = (12, 12),
        activation: str = "relu",
        seed: int | None = None,
        device: torch.device | str | None = None,
        out_key: str | tuple[str, ...] | None = None,
        frame: Frame = IMAGE,
        min_input_scale: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        if num_models < 2:
            raise ValueError(f"an ensemble needs num_models >= 2, got {num_models}")
        self.members = nn.ModuleList(
            TissueDynamics(
                num_points,
                num_arms,
                hidden_sizes=hidden_sizes,
                activation=activation,
                seed=None if seed is None else seed + k,
                device=device,
                frame=frame,
                min_input_scale=min_input_scale,
            )
            for k in range(num_models)
        )
        self.num_points, self.num_arms = int(num_points), int(num_arms)
        self.frame = frame
        self.in_keys = [frame.tissue_key, frame.robot_key, "action"]
        if out_key is None:
            out_key = ("next", frame.tissue_key)
        key = (out_key,) if isinstance(out_key, str) else tuple(out_key)
        std_key = (*key[:-1], key[-1] + "_std")
        self.out_keys = [out_key, std_key if len(std_key) > 1 else std_key[0]]

    def __len__(self) -> int:
        return len(self.members)

    @property
    def device(self) -> torch.device:
        return self.members[0].device

    def velocity_stats(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and standard deviation over members of the velocity, each ``[..., P, 2]``."""
        stacked = torch.stack([m.velocity(tissue_px, robot_px, action) for m in self.members])
        return stacked.mean(0), stacked.std(0)

    def velocity(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Mean velocity over members, pixels per control period, ``[..., P, 2]``."""
        return self.velocity_stats(tissue_px, robot_px, action)[0]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tissue, robot, action = read_inputs(self, tensordict)
        mean, std = self.velocity_stats(tissue, robot, action)
        tensordict.set(self.out_keys[0], tissue + mean)
        tensordict.set(self.out_keys[1], std)
        return tensordict

    @torch.no_grad()
    def fused_layers(self) -> FusedLayers:
        """The ensemble mean as one wide MLP: members side by side, outputs averaged.

        Hidden layers are block-diagonal, so the planners' fast path evaluates all members in
        the same matrix products, and the result equals :meth:`velocity` exactly.
        """
        fused = [m.fused_layers() for m in self.members]
        activations = {f[2] for f in fused}
        if len(activations) != 1:
            raise ValueError("ensemble members must share one activation to be fused")
        depth = len(fused[0][0])
        weights, biases = [], []
        for i in range(depth):
            ws = [f[0][i] for f in fused]
            bs = [f[1][i] for f in fused]
            if i == 0:
                w, b = torch.cat(ws, 0), torch.cat(bs, 0)
            elif i == depth - 1:
                w, b = torch.cat(ws, 1) / len(ws), torch.stack(bs).mean(0)
            else:
                w, b = torch.block_diag(*ws), torch.cat(bs, 0)
            weights.append(w)
            biases.append(b)
        if depth == 1:  # no hidden layer: the mean of affine maps is affine
            weights = [torch.stack([f[0][0] for f in fused]).mean(0)]
            biases = [torch.stack([f[1][0] for f in fused]).mean(0)]
        return weights, biases, activations.pop()
