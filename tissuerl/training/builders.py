"""Builders that turn plain settings into the loops' parts (planners, learners, demo files)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from tissuerl.data import MixedReplayBuffer, make_buffer
from tissuerl.models import TissueDynamics
from tissuerl.planners import PlannerSettings, StepSchedule, list_planners, parse_step
from tissuerl.planners import make_planner as _make_planner

__all__ = [
    "demo_files",
    "make_learner_parts",
    "make_planner",
    "parse_step",
]


def make_planner(
    name: str,
    model: torch.nn.Module | None,
    *,
    workspace_px: torch.Tensor,
    num_candidates: int = PlannerSettings.num_candidates,
    horizon: int = PlannerSettings.horizon,
    step_px: float | StepSchedule | None = None,
    max_step_px: float = PlannerSettings.max_step_px,
    seed: int | None = None,
):
    """A registered planner by name (:func:`tissuerl.planners.make_planner` with keywords)."""
    settings = PlannerSettings(num_candidates, horizon, step_px, max_step_px, seed)
    return _make_planner(name, model, workspace_px=workspace_px, settings=settings)


def __getattr__(name: str):
    if name == "PLANNERS":
        warnings.warn(
            "tissuerl.training.builders.PLANNERS is deprecated; use "
            "tissuerl.planners.list_planners()",
            DeprecationWarning,
            stacklevel=2,
        )
        return tuple(list_planners())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
