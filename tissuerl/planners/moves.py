"""The paper's discrete wrist moves, shared by the planners and by epsilon-greedy exploration.

Index order (binding, see ``design.md``): 0 stop, 1 left (-u), 2 right (+u), 3 up (-v),
4 down (+v). A move is a unit displacement in image space; planners multiply it by a step in
pixels.
"""

from __future__ import annotations

import torch

__all__ = [
    "MOVE_NAMES",
    "NUM_MOVES",
    "MOVES",
    "move_displacements",
    "random_moves",
]

MOVE_NAMES: tuple[str, ...] = ("stop", "left", "right", "up", "down")
NUM_MOVES: int = len(MOVE_NAMES)

#: Unit displacement ``(du, dv)`` of each move, float32 ``[NUM_MOVES, 2]``.
MOVES: torch.Tensor = torch.tensor(
    [[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]], dtype=torch.float32
)


def move_displacements(moves: torch.Tensor, step_px: float | torch.Tensor) -> torch.Tensor:
    """Image-space displacements of integer moves.

    Args:
        moves: move indices, integer tensor ``[..., A]`` with values in ``[0, NUM_MOVES)``.
        step_px: step in pixels; a float or a tensor broadcastable to ``[..., A, 1]``.

    Returns:
        Displacements in pixels, float32 ``[..., A, 2]``, on ``moves``' device.
    """
    return MOVES.to(moves.device)[moves.long()] * step_px


def random_moves(
    shape: tuple[int, ...] | torch.Size,
    *,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Uniformly random move indices (the paper's exploration), int64 tensor of ``shape``.

    Args:
        shape: output shape, typically ``[..., A]``.
        generator: source of randomness (on ``device``); ``None`` uses torch's default one.
        device: where the indices live.
    """
    return torch.randint(0, NUM_MOVES, tuple(shape), generator=generator, device=device)
