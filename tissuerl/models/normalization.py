"""Affine feature normalisation fitted on data, saved with the model's ``state_dict``."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["Normalizer"]


class Normalizer(nn.Module):
    """Per-feature ``(x - loc) / scale`` with buffers, identity until :meth:`fit` is called.

    Written here rather than taken from torchrl's ``ObservationNorm``: that is an env transform
    keyed on tensordict entries, while the world model needs the same statistics on its raw
    input vector, inside the module, and foldable into its first and last layers for planning.

    Args:
        size: number of features (last dimension).
        min_scale: smallest scale kept, so constant features (a fixed arm) do not divide by 0.
    """

    def __init__(self, size: int, *, min_scale: float = 1e-3) -> None:
        super().__init__()
        self.min_scale = float(min_scale)
        self.register_buffer("loc", torch.zeros(size))
        self.register_buffer("scale", torch.ones(size))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, data: torch.Tensor, floor: torch.Tensor | float | None = None) -> Normalizer:
        """Sets ``loc``/``scale`` to the mean/std of ``data`` ``[..., size]``; returns self.

        Args:
            data: samples ``[..., size]``.
            floor: smallest scale per feature (``[size]`` or one number), for features whose
                spread in ``data`` is narrower than what the model will be asked about later
                (three demonstrations that hardly lift the wrists, before targets that do).
        """
        flat = data.reshape(-1, data.shape[-1]).to(self.loc)
        if flat.shape[0] < 2:
            raise ValueError("Normalizer.fit needs at least 2 samples")
        self.loc.copy_(flat.mean(0))
        std = flat.std(0)
        if floor is not None:
            std = torch.maximum(std, torch.as_tensor(floor).to(std))
        self.scale.copy_(torch.where(std < self.min_scale, torch.ones_like(std), std))
        self.fitted.fill_(True)
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc) / self.scale

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        """Undoes :meth:`forward`."""
        return y * self.scale + self.loc
