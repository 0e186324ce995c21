"""Builders that turn plain settings into the loops' parts (planners, learners, demo files)."""

from __future__ import annotations

from pathlib import Path

import torch

from tissuerl.data import MixedReplayBuffer, make_buffer
from tissuerl.models import TissueDynamics
from tissuerl.planners import CEM, JacobianServo, RandomShooting, StepSchedule

__all__ = [
    "PLANNERS",
    "demo_files",
    "make_learner_parts",
    "make_planner",
    "parse_step",
]

PLANNERS = ("random", "cem", "jacobian")


def parse_step(step: str | float | None) -> float | StepSchedule:
    """``"variable"``/``None`` -> the paper's 5/2/1 px schedule; ``"robot"`` -> 8/4 px; a number."""
    if step is None or step == "variable":
        return StepSchedule()
    if step == "robot":
        return StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))
    return float(step)


def make_planner(
    name: str,
    model: torch.nn.Module | None,
    *,
    workspace_px: torch.Tensor,
    num_candidates: int = 10_000,
    horizon: int = 12,
    step_px: float | StepSchedule | None = None,
    max_step_px: float = 10.0,
    seed: int | None = None,
):
    """A planner by name: ``random`` (the paper's random shooting), ``cem`` or ``jacobian``.

    ``jacobian`` is the model-free baseline (no world model); its step limit is the largest
    step of ``step_px``.
    """
    if name == "random":
        return RandomShooting(
            model,
            num_candidates=num_candidates,
            horizon=horizon,
            step_px=step_px,
            workspace_px=workspace_px,
            seed=seed,
        )
    if name == "cem":
        # CEM refines its sampling: a fifth of the random-shooting budget per iteration.
        return CEM(
            model,
            num_candidates=max(num_candidates // 5, 50),
            horizon=horizon,
            step_px=step_px,
            workspace_px=workspace_px,
            seed=seed,
        )
    if name == "jacobian":
        schedule = step_px if step_px is not None else StepSchedule()
        biggest = max(schedule.steps_px) if isinstance(schedule, StepSchedule) else schedule
        limit = min(float(biggest), max_step_px)
        return JacobianServo(max_step_px=limit, workspace_px=workspace_px)
    raise ValueError(f"unknown planner {name!r}; choose one of {PLANNERS}")


def make_learner_parts(
    num_points: int, num_arms: int, *, seed: int, capacity: int = 100_000
) -> tuple[TissueDynamics, MixedReplayBuffer]:
    """The paper's world model (2 x 12 ReLU) and empty demonstration/exploration buffers."""
    model = TissueDynamics(num_points, num_arms, seed=seed)
    buffers = MixedReplayBuffer(
        make_buffer(capacity, seed=seed + 1), make_buffer(capacity, seed=seed + 2), seed=seed + 3
    )
    return model, buffers


def demo_files(out_dir: str | Path) -> list[Path]:
    """Demonstrations in ``out_dir`` (``*.mkv`` videos, ``*.bag`` ROS bags), sorted."""
    out_dir = Path(out_dir)
    if out_dir.is_file():
        return [out_dir]
    files = sorted(p for p in out_dir.iterdir() if p.suffix.lower() in (".mkv", ".bag"))
    if not files:
        raise FileNotFoundError(f"no demonstrations (*.mkv, *.bag) in {out_dir}")
    return files
