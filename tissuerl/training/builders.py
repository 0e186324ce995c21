"""Builders that turn plain settings into the loops' parts (planners, learners, demo files)."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from tissuerl.data import MixedReplayBuffer, make_buffer
from tissuerl.frames import IMAGE, Frame
from tissuerl.models import TissueDynamics, TissueDynamicsEnsemble
from tissuerl.planners import (
    PlannerSettings,
    StepSchedule,
    list_planners,
    parse_step,
    planner_entry,
)
from tissuerl.planners import make_planner as _make_planner
from tissuerl.planners.rollout import StateCost

__all__ = [
    "demo_files",
    "explore_step",
    "make_learner_parts",
    "make_planner",
    "model_members",
    "parse_step",
    "task_step",
]

#: Ensemble size when a planner needs an ensemble and none is asked for (PETS uses 5).
DEFAULT_MEMBERS = 5

#: Hidden layers of the world model per frame: the paper's 2 x 12 for its 16 -> 8 image map;
#: the camera frame's 24 -> 12 map gets 3 x 32. On the 3-D task, LfD from three stereo
#: demonstration videos reached 3 of 10 tuning targets with 2 x 12, 12 of 20 with 2 x 32,
#: 6 of 10 with 2 x 64 and 15 of 20 with 3 x 32 (seeds 5000-5019, 150 actions, N = 3,000).
DEFAULT_HIDDEN = {"image": (12, 12), "camera": (32, 32, 32)}

#: Floors on the model's input scales per frame, ``(positions, action)`` in the frame's unit
#: (:class:`~tissuerl.models.TissueDynamics`'s ``min_input_scale``); the image frame's scales
#: are the data's alone, as before. The 3-D task's three demonstrations move the wrists by a
#: spread of 0.2 mm in depth and 2-3 mm across, with actions of 0.1-0.25 mm, while its targets
#: lift the wrists up to 12 mm and place them in 20 mm boxes, and planners move 1.5 mm: a scale
#: fitted on the demonstrations put those states tens of spreads out. With 3 mm and 1 mm, LfD
#: with Gaussian CEM reached 18 of 20 tuning targets, against 15 without (seeds 5000-5019).
DEFAULT_MIN_INPUT_SCALE = {"camera": (3.0, 1.0)}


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
    risk: float = PlannerSettings.risk,
    state_cost: StateCost | None = None,
    frame: Frame | None = None,
):
    """A registered planner by name (:func:`tissuerl.planners.make_planner` with keywords)."""
    settings = PlannerSettings(
        num_candidates, horizon, step_px, max_step_px, seed, risk, state_cost, frame
    )
    return _make_planner(name, model, workspace_px=workspace_px, settings=settings)


def task_step(env, step: str | float | None = "variable") -> float | StepSchedule:
    """``step`` on ``env``'s task: ``"variable"`` (or ``None``) is the task's own schedule where
    its spec has one (``env.task_spec.step_schedule``: a camera-frame task's, in mm), else the
    paper's 5 / 2 / 1 px; ``"robot"`` and numbers as :func:`parse_step` reads them.

    Raises:
        ValueError: ``"robot"`` (the paper's robot schedule, in pixels) on a task with its own
            schedule in another unit.
    """
    schedule = getattr(getattr(env, "task_spec", None), "step_schedule", None)
    if schedule is None:
        return parse_step(step)
    if step is None or step == "variable":
        return schedule
    if step == "robot":
        raise ValueError(
            "step 'robot' is the paper's robot schedule in pixels; this task has its own "
            f"schedule in its frame's unit ({schedule}): use 'variable' or a step in that unit"
        )
    return parse_step(step)


def explore_step(env, default: float) -> float:
    """The size of a random exploration move on ``env``: ``default`` (the paper's 5 px,
    ``MBRLConfig.explore_step_px``), or the largest step of the task's own schedule where it
    has one (a camera-frame task's 1.5 mm)."""
    schedule = getattr(getattr(env, "task_spec", None), "step_schedule", None)
    return float(default) if schedule is None else float(max(schedule.steps_px))


def model_members(planner: str, members: int | None = None) -> int:
    """World-model members for ``planner``: ``members`` if given, else 5 for a planner over
    an ensemble's members and 1 (the paper's single MLP) for the others.

    Raises:
        ValueError: fewer than 2 members for a planner that needs an ensemble, or < 1.
    """
    needs = planner_entry(planner).ensemble
    if members is None:
        return DEFAULT_MEMBERS if needs else 1
    if members < 1 or (needs and members < 2):
        least = 2 if needs else 1
        raise ValueError(f"planner {planner!r} needs >= {least} model members, got {members}")
    return int(members)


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
    num_points: int,
    num_arms: int,
    *,
    seed: int,
    capacity: int = 100_000,
    members: int = 1,
    frame: Frame = IMAGE,
    hidden_sizes: tuple[int, ...] | None = None,
) -> tuple[TissueDynamics | TissueDynamicsEnsemble, MixedReplayBuffer]:
    """The paper's world model (2 x 12 ReLU; an ensemble of ``members`` of them when > 1) and
    empty demonstration/exploration buffers, in the task's ``frame`` (``env.frame``);
    ``hidden_sizes`` default to the frame's (:data:`DEFAULT_HIDDEN`), and so do the floors on
    its input scales (:data:`DEFAULT_MIN_INPUT_SCALE`)."""
    hidden = DEFAULT_HIDDEN.get(frame.name, (12, 12)) if hidden_sizes is None else hidden_sizes
    kwargs = dict(
        seed=seed,
        frame=frame,
        hidden_sizes=hidden,
        min_input_scale=DEFAULT_MIN_INPUT_SCALE.get(frame.name),
    )
    if members > 1:
        model = TissueDynamicsEnsemble(members, num_points, num_arms, **kwargs)
    else:
        model = TissueDynamics(num_points, num_arms, **kwargs)
    buffers = MixedReplayBuffer(
        make_buffer(capacity, seed=seed + 1),
        make_buffer(capacity, seed=seed + 2),
        seed=seed + 3,
        frame=frame,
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
