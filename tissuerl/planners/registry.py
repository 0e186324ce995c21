"""Named planners: ``make_planner(name, model, ...)``, ``list_planners()``, ``register_planner``.

The command line's ``--planner`` choices come from here, so a planner registered in a user's
script is selectable like the built-in ones. A builder takes the world model (``None`` for a
model-free planner), the wrists' workspace and one :class:`PlannerSettings`.

Examples:
    >>> from tissuerl.planners import list_planners
    >>> list_planners()
    ['cem', 'jacobian', 'pets', 'pets-cem', 'random']
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import torch

from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.base import Planner
from tissuerl.planners.cem import CEM, GaussianCEM
from tissuerl.planners.jacobian import JacobianServo
from tissuerl.planners.random_shooting import RandomShooting
from tissuerl.planners.rollout import StateCost
from tissuerl.planners.schedule import StepSchedule
from tissuerl.registry import Registry

__all__ = [
    "PlannerEntry",
    "PlannerSettings",
    "UnknownPlannerError",
    "list_planners",
    "make_planner",
    "parse_step",
    "planner_entry",
    "register_planner",
]


class UnknownPlannerError(KeyError):
    """No planner is registered under that name."""


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """Per-run planner settings; the defaults are the paper's robot MPC (Methods).

    Args:
        num_candidates: candidate move sequences per step ``N`` (paper: 10,000).
        horizon: planning horizon ``H``, control periods (paper: 12).
        step_px: move size in pixels, or a :class:`StepSchedule`; ``None``: the paper's
            variable schedule (5 / 2 / 1 px).
        max_step_px: the env's action bound, pixels (a model-free servo's step limit).
        seed: seed of the planner's sampling.
        risk: weight of an ensemble's disagreement in the cost, for the planners that
            propagate every member (``"pets"``, ``"pets-cem"``): > 0 averse, < 0 seeking.
        state_cost: a cost on predicted states added to the task cost, for the planners
            over a model (``(tissue_px, robot_px) -> px²``, e.g. an
            :class:`~tissuerl.planners.OcclusionCost`); ``None``: none.
        frame: the positions' frame (``env.frame``); ``None``: the model's, and the image
            frame for a model-free planner. Steps and bounds are in its unit.
    """

    num_candidates: int = 10_000
    horizon: int = 12
    step_px: float | StepSchedule | None = None
    max_step_px: float = 10.0
    seed: int | None = None
    risk: float = 0.0
    state_cost: StateCost | None = None
    frame: Frame | None = None

    def __post_init__(self) -> None:
        if self.num_candidates < 1 or self.horizon < 1:
            raise ValueError("PlannerSettings: num_candidates and horizon must be >= 1")


Builder = Callable[[torch.nn.Module | None, torch.Tensor, PlannerSettings], Planner]


@dataclasses.dataclass(frozen=True)
class PlannerEntry:
    """A registered planner.

    Args:
        name: the registry key (``--planner NAME``).
        build: ``(model, workspace_px, settings) -> Planner``.
        uses_model: False for a model-free planner (the loops then learn nothing).
        description: one line for listings and ``--help``.
        ensemble: its model must be an ensemble (callers build a
            :class:`~tissuerl.models.TissueDynamicsEnsemble`, see
            :func:`tissuerl.training.builders.make_learner_parts`).
    """

    name: str
    build: Builder
    uses_model: bool = True
    description: str = ""
    ensemble: bool = False


_PLANNERS: Registry[PlannerEntry] = Registry(
    "planner", UnknownPlannerError, "tissuerl.planners.register_planner"
)


def register_planner(
    name: str,
    build: Builder,
    *,
    uses_model: bool = True,
    description: str = "",
    ensemble: bool = False,
    overwrite: bool = False,
) -> PlannerEntry:
    """Register a planner builder under ``name`` (fields as :class:`PlannerEntry`).

    Raises:
        ValueError: ``name`` is taken (pass ``overwrite=True``).
    """
    entry = PlannerEntry(name, build, uses_model, description, ensemble)
    return _PLANNERS.add(name, entry, overwrite=overwrite)


def list_planners() -> list[str]:
    """Names of the registered planners, sorted."""
    return _PLANNERS.names()


def planner_entry(name: str) -> PlannerEntry:
    """The registered planner ``name``.

    Raises:
        UnknownPlannerError: no such planner (the message lists the registered ones).
    """
    return _PLANNERS.get(name)


def make_planner(
    name: str,
    model: torch.nn.Module | None,
    *,
    workspace_px: torch.Tensor,
    settings: PlannerSettings | None = None,
    **fields,
) -> Planner:
    """A planner by name, with ``settings`` (or its fields as keywords) applied.

    Args:
        name: a name from :func:`list_planners`.
        model: the world model (``None`` for a model-free planner).
        workspace_px: per-arm wrist squares ``[A, 2, 2]`` pixels.
        settings: per-run settings (default :class:`PlannerSettings`).
        **fields: fields of :class:`PlannerSettings` replacing those of ``settings``.

    Raises:
        ValueError: a ``risk`` for a planner without a risk term, or a ``state_cost`` for a
            model-free one (it predicts no states to cost).
    """
    settings = dataclasses.replace(settings or PlannerSettings(), **fields)
    entry = planner_entry(name)
    if settings.risk != 0.0 and not entry.ensemble:
        ensembles = [n for n in list_planners() if planner_entry(n).ensemble]
        raise ValueError(
            f"planner {name!r} has no risk term (risk={settings.risk}); the planners over an "
            f"ensemble's members have one: {', '.join(ensembles)}"
        )
    if settings.state_cost is not None and not entry.uses_model:
        raise ValueError(
            f"planner {name!r} is model-free: it predicts no states, so it cannot weigh a "
            f"state cost ({settings.state_cost!r}); use a planner over a model"
        )
    return entry.build(model, workspace_px, settings)


def parse_step(step: str | float | None) -> float | StepSchedule:
    """``"variable"``/``None`` -> the paper's 5/2/1 px schedule; ``"robot"`` -> 8/4 px; a number."""
    if step is None or step == "variable":
        return StepSchedule()
    if step == "robot":
        return StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))
    return float(step)


def _random(model, workspace_px, s: PlannerSettings, propagation: str = "mean") -> Planner:
    return RandomShooting(
        model,
        num_candidates=s.num_candidates,
        horizon=s.horizon,
        step_px=s.step_px,
        workspace_px=workspace_px,
        seed=s.seed,
        propagation=propagation,
        risk=s.risk,
        state_cost=s.state_cost,
        frame=s.frame,
    )


def _cem(model, workspace_px, s: PlannerSettings, propagation: str = "mean") -> Planner:
    # CEM refines its sampling: a fifth of the random-shooting budget per iteration.
    return CEM(
        model,
        num_candidates=max(s.num_candidates // 5, 50),
        horizon=s.horizon,
        step_px=s.step_px,
        workspace_px=workspace_px,
        seed=s.seed,
        propagation=propagation,
        risk=s.risk,
        state_cost=s.state_cost,
        frame=s.frame,
    )


def _largest_step(s: PlannerSettings) -> float:
    """The schedule's largest step, within the env's action bound."""
    schedule = s.step_px if s.step_px is not None else StepSchedule()
    biggest = max(schedule.steps_px) if isinstance(schedule, StepSchedule) else schedule
    return min(float(biggest), s.max_step_px)


def _gaussian_cem(model, workspace_px, s: PlannerSettings) -> Planner:
    # Continuous moves in any direction, each coordinate up to the schedule's largest step;
    # a fifth of the random-shooting budget per iteration, as for the discrete CEM.
    return GaussianCEM(
        model,
        num_candidates=max(s.num_candidates // 5, 50),
        horizon=s.horizon,
        max_step_px=_largest_step(s),
        workspace_px=workspace_px,
        seed=s.seed,
        state_cost=s.state_cost,
        frame=s.frame,
    )


def _jacobian(model, workspace_px, s: PlannerSettings) -> Planner:
    # The model-free baseline: its step limit is the schedule's largest step.
    return JacobianServo(
        max_step_px=_largest_step(s),
        workspace_px=workspace_px,
        frame=s.frame or IMAGE,
    )


register_planner("random", _random, description="the paper's random shooting with best prefix")
register_planner("cem", _cem, description="cross-entropy method over the discrete moves")
register_planner(
    "gaussian-cem",
    _gaussian_cem,
    description="cross-entropy method over continuous moves (the 3-D task's best)",
)
register_planner(
    "jacobian", _jacobian, uses_model=False, description="model-free image-Jacobian servo"
)
register_planner(
    "pets",
    functools.partial(_random, propagation="members"),
    ensemble=True,
    description="random shooting over every ensemble member, with a risk term (PETS)",
)
register_planner(
    "pets-cem",
    functools.partial(_cem, propagation="members"),
    ensemble=True,
    description="CEM over every ensemble member, with a risk term",
)
