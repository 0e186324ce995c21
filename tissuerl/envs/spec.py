"""What every backend of the task agrees on, and the action rule they share.

:class:`TaskSpec` holds the counts, bounds, timing and thresholds; :func:`bound_and_clip` turns
an action into desired wrist pixels (the bound, then the workspace square). Both are pure:
no env, no torch (:mod:`tissuerl.envs.contract` builds the env on them).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from tissuerl.costs import SUCCESS_PX2
from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.schedule import StepSchedule

__all__ = ["TaskSpec", "bound_and_clip"]


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """What every backend of the task agrees on: counts, bounds, timing and thresholds.

    Args:
        num_points: tissue points ``P``.
        num_arms: arms ``A``.
        max_step_px: bound on each wrist's commanded displacement per step, pixels.
        control_period: seconds per env step (the paper's 0.5 s).
        success_px2: the episode terminates below this total error, px² (the paper's 50).
        max_steps: the episode is truncated after this many steps (the paper's 1,000).
        image_width: camera image width, pixels.
        image_height: camera image height, pixels.
        frame: where positions and actions live (:data:`~tissuerl.frames.IMAGE`: pixels;
            :data:`~tissuerl.frames.CAMERA`: millimetres in a stereo camera's frame, where
            ``max_step_px`` is in mm and ``success_px2`` in mm²).
        step_schedule: the task's own step-size schedule in the frame's unit, or ``None``
            for the paper's (5 / 2 / 1 px): a task in millimetres must give one.
    """

    num_points: int = 4
    num_arms: int = 2
    max_step_px: float = 10.0
    control_period: float = 0.5
    success_px2: float = SUCCESS_PX2
    max_steps: int = 1000
    image_width: int = 644
    image_height: int = 482
    frame: Frame = IMAGE
    step_schedule: StepSchedule | None = None

    def __post_init__(self) -> None:
        for name in ("num_points", "num_arms", "max_steps", "image_width", "image_height"):
            if getattr(self, name) < 1:
                raise ValueError(f"TaskSpec.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_step_px", "control_period", "success_px2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TaskSpec.{name} must be positive, got {getattr(self, name)}")

    @classmethod
    def of(cls, config: Any) -> TaskSpec:
        """The spec of any task configuration that has these attributes (e.g. ``TissueConfig``)."""
        if isinstance(config, cls):
            return config
        # ``frame`` and ``step_schedule`` are optional: without them, the paper's image task
        optional = ("frame", "step_schedule")
        names = [f.name for f in dataclasses.fields(cls) if f.name not in optional]
        missing = [n for n in names if not hasattr(config, n)]
        if missing:
            raise TypeError(f"{type(config).__name__} is no task configuration: lacks {missing}")
        try:
            fields = {n: getattr(config, n) for n in names}
            return cls(
                **fields,
                frame=getattr(config, "frame", IMAGE),
                step_schedule=getattr(config, "step_schedule", None),
            )
        except ValueError as exc:  # name the user's class, not ours
            raise ValueError(str(exc).replace("TaskSpec.", f"{type(config).__name__}.")) from None


def bound_and_clip(
    wrist_px: np.ndarray, action: np.ndarray, max_step_px: float, workspace_px: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Desired wrist pixels for an action, after the action bound and the workspace square.

    Args:
        wrist_px: current wrist pixels ``[..., A, D]`` (``D`` = 2, or 3 in a camera frame).
        action: commanded displacement, pixels ``[..., A, D]``.
        max_step_px: bound on each coordinate of the displacement, pixels.
        workspace_px: per-arm boxes ``[..., A, 2, D]`` = ``[lower corner, upper corner]``
            (``[[u_min, v_min], [u_max, v_max]]`` in the image).

    Returns:
        ``(desired_px [..., A, 2], clipped [..., A])``: ``clipped`` is True for an arm whose
        action the bound or the workspace changed (reported, never silently applied).
    """
    action = np.asarray(action, dtype=np.float64)
    bounded = np.clip(action, -max_step_px, max_step_px)
    want = np.asarray(wrist_px, dtype=np.float64) + bounded
    desired = np.clip(want, workspace_px[..., 0, :], workspace_px[..., 1, :])
    clipped = np.any(np.abs(desired - want) > 1e-9, axis=-1) | np.any(bounded != action, axis=-1)
    return desired, clipped
