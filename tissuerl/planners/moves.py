"""The paper's discrete wrist moves, shared by the planners and by epsilon-greedy exploration.

Index order (binding, see ``design.md``): 0 stop, 1 left (-u), 2 right (+u), 3 up (-v),
4 down (+v). A move is a unit displacement in image space; planners multiply it by a step in
pixels. A task in another frame (:data:`tissuerl.frames.CAMERA`: seven moves in millimetres)
passes its ``frame``; :data:`MOVES` and :data:`NUM_MOVES` are the image frame's.
"""

from __future__ import annotations

import torch

from tissuerl.frames import IMAGE, Frame

__all__ = [
    "MOVE_NAMES",
    "NUM_MOVES",
    "MOVES",
    "move_displacements",
    "random_moves",
]

MOVE_NAMES: tuple[str, ...] = IMAGE.move_names
NUM_MOVES: int = IMAGE.num_moves

#: Unit displacement ``(du, dv)`` of each move, float32 ``[NUM_MOVES, 2]``.
MOVES: torch.Tensor = IMAGE.move_table()


def move_displacements(
    moves: torch.Tensor, step_px: float | torch.Tensor, frame: Frame = IMAGE
) -> torch.Tensor:
    """Displacements of integer moves in the frame's unit.

    Args:
        moves: move indices, integer tensor ``[..., A]`` with values in
            ``[0, frame.num_moves)``.
        step_px: step in the frame's unit; a float or a tensor broadcastable to
            ``[..., A, 1]``.
        frame: the task's frame (default: the image's five moves).

    Returns:
        Displacements, float32 ``[..., A, frame.dim]``, on ``moves``' device.
    """
    table = MOVES if frame is IMAGE else frame.move_table()
    return table.to(moves.device)[moves.long()] * step_px


def random_moves(
    shape: tuple[int, ...] | torch.Size,
    *,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
    frame: Frame = IMAGE,
) -> torch.Tensor:
    """Uniformly random move indices (the paper's exploration), int64 tensor of ``shape``.

    Args:
        shape: output shape, typically ``[..., A]``.
        generator: source of randomness (on ``device``); ``None`` uses torch's default one.
        device: where the indices live.
        frame: the task's frame, whose moves are drawn.
    """
    return torch.randint(0, frame.num_moves, tuple(shape), generator=generator, device=device)
