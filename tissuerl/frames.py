"""The frame a task's positions live in: image pixels (the paper's) or camera millimetres (3-D).

A :class:`Frame` names what every component that reads positions must agree on: the
observation keys (``tissue_px`` or ``tissue_mm``), the unit and number of coordinates, and the
discrete wrist moves the planners and exploration draw from. The paper's task is
:data:`IMAGE`: pixels ``(u, v)``, five moves. A task seen by a stereo camera is
:data:`CAMERA`: millimetres ``(x, y, z)`` in the left camera's OpenCV frame (x right, y down,
z forward along the optical axis), and seven moves, the paper's five plus towards the camera
(``lift``, -z, for a camera looking down on the tissue) and away from it (``lower``, +z).

Models, planners, buffers and loops take a ``frame`` (default :data:`IMAGE`) and read
``frame.tissue_key`` and so on; a task declares its frame in its spec
(:class:`~tissuerl.envs.TaskSpec`), and ``env.frame`` hands it on. Thresholds and steps keep
their ``_px``/``_px2`` names throughout the library and are in the frame's unit (mm, mm² for
:data:`CAMERA`).
"""

from __future__ import annotations

import dataclasses

import torch

__all__ = ["CAMERA", "FRAMES", "IMAGE", "Frame", "frame_named"]


@dataclasses.dataclass(frozen=True)
class Frame:
    """Where positions live: keys, unit, coordinate count and discrete moves.

    Args:
        name: the frame's name (``"image"``, ``"camera"``).
        unit: the positions' unit, used in key names (``"px"``, ``"mm"``).
        dim: coordinates per position (2 or 3).
        move_names: the discrete moves' names; index 0 is ``"stop"``.
        moves: each move's unit displacement, ``len(move_names)`` tuples of ``dim`` numbers.
    """

    name: str
    unit: str
    dim: int
    move_names: tuple[str, ...]
    moves: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        if self.dim < 1:
            raise ValueError(f"Frame.dim must be >= 1, got {self.dim}")
        if len(self.moves) != len(self.move_names) or any(len(m) != self.dim for m in self.moves):
            raise ValueError(
                f"Frame {self.name!r}: need one {self.dim}-vector per move name, got "
                f"{len(self.moves)} moves for {len(self.move_names)} names"
            )
        if self.move_names[0] != "stop" or any(self.moves[0]):
            raise ValueError(f"Frame {self.name!r}: move 0 must be 'stop', a zero displacement")

    # A built-in frame stays itself through copies and pickles (a learner deep-copied per
    # episode, a Ray task's arguments): planners pick their fast path by ``frame is IMAGE``.
    def __copy__(self) -> Frame:
        return self

    def __deepcopy__(self, memo: dict) -> Frame:
        return self

    def __reduce__(self):
        if FRAMES.get(self.name) == self:
            return (frame_named, (self.name,))
        return super().__reduce__()

    @property
    def tissue_key(self) -> str:
        """Key of the tissue points' positions, ``[*B, P, dim]``."""
        return f"tissue_{self.unit}"

    @property
    def robot_key(self) -> str:
        """Key of the wrists' positions, ``[*B, A, dim]``."""
        return f"robot_{self.unit}"

    @property
    def target_key(self) -> str:
        """Key of the tissue points' targets, ``[*B, P, dim]``."""
        return f"target_{self.unit}"

    @property
    def error_key(self) -> str:
        """Key of the total error, ``[*B, 1]``, in the unit squared."""
        return f"error_{self.unit}2"

    @property
    def residual_key(self) -> str:
        """Key of each wrist's distance from its commanded position, ``[*B, A]``."""
        return f"servo_residual_{self.unit}"

    @property
    def num_moves(self) -> int:
        """Number of discrete moves (stop included)."""
        return len(self.moves)

    def move_table(self, device: torch.device | str | None = None) -> torch.Tensor:
        """Unit displacement of each move, float32 ``[num_moves, dim]``."""
        return torch.tensor(self.moves, dtype=torch.float32, device=device)


#: The paper's frame: pixels ``(u, v)``; moves 0 stop, 1 left (-u), 2 right (+u), 3 up (-v),
#: 4 down (+v).
IMAGE = Frame(
    name="image",
    unit="px",
    dim=2,
    move_names=("stop", "left", "right", "up", "down"),
    moves=((0.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)),
)

#: A stereo camera's frame: millimetres ``(x, y, z)`` in the left camera's OpenCV frame; the
#: image frame's five moves, then 5 lift (-z, towards the camera), 6 lower (+z).
CAMERA = Frame(
    name="camera",
    unit="mm",
    dim=3,
    move_names=("stop", "left", "right", "up", "down", "lift", "lower"),
    moves=(
        (0.0, 0.0, 0.0),
        (-1.0, 0.0, 0.0),
        (1.0, 0.0, 0.0),
        (0.0, -1.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, 0.0, -1.0),
        (0.0, 0.0, 1.0),
    ),
)

#: The built-in frames by name.
FRAMES: dict[str, Frame] = {f.name: f for f in (IMAGE, CAMERA)}


def frame_named(name: str | Frame) -> Frame:
    """A built-in frame by name (or the frame itself)."""
    if isinstance(name, Frame):
        return name
    try:
        return FRAMES[name]
    except KeyError:
        raise ValueError(f"unknown frame {name!r}; built-in frames: {sorted(FRAMES)}") from None
