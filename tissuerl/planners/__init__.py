"""MPC planners over learned tissue dynamics, the step-size schedule, and baselines.

A planner is a TensorDict module: it reads ``tissue_px``, ``robot_px`` and ``target_px`` and
writes ``action``, so ``env.rollout(n, policy=planner)`` works. Write your own by subclassing
:class:`Planner` and implementing ``plan(tissue_px, robot_px, target_px) -> action``; register
it with :func:`register_planner` to make it selectable by name (``--planner``).
"""

from __future__ import annotations

from tissuerl.planners.base import Planner
from tissuerl.planners.cem import CEM, GaussianCEM
from tissuerl.planners.jacobian import JacobianServo
from tissuerl.planners.members import MemberRollout
from tissuerl.planners.moves import MOVE_NAMES, MOVES, NUM_MOVES, move_displacements, random_moves
from tissuerl.planners.occlusion import InstrumentView, OcclusionCost
from tissuerl.planners.random_shooting import RandomShooting
from tissuerl.planners.registry import (
    PlannerEntry,
    PlannerSettings,
    UnknownPlannerError,
    list_planners,
    make_planner,
    parse_step,
    planner_entry,
    register_planner,
)
from tissuerl.planners.rollout import CandidateRollout, best_prefix
from tissuerl.planners.schedule import StepSchedule
from tissuerl.planners.shooting import ShootingPlanner

__all__ = [
    "Planner",
    "ShootingPlanner",
    "RandomShooting",
    "CEM",
    "GaussianCEM",
    "JacobianServo",
    "StepSchedule",
    "CandidateRollout",
    "MemberRollout",
    "InstrumentView",
    "OcclusionCost",
    "best_prefix",
    "MOVES",
    "MOVE_NAMES",
    "NUM_MOVES",
    "move_displacements",
    "random_moves",
    "PlannerEntry",
    "PlannerSettings",
    "UnknownPlannerError",
    "list_planners",
    "make_planner",
    "parse_step",
    "planner_entry",
    "register_planner",
]
