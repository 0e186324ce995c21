"""The built-in tasks: the paper's tissue and harder ones, each a frozen configuration.

Each task is a :class:`~tissuerl.envs.TissueConfig` registered by name (``tissuerl.make``).
Where a value is not the paper's, its comment says where it comes from. Measured difficulty
(initial errors, nonlinearity, what the Jacobian baseline and the learned methods reach, speed)
is on each task's card: ``python benchmarks/task_cards.py``, shown in ``docs/tasks.md``.
"""

from __future__ import annotations

import dataclasses

from tissuerl.envs.registry import register_task
from tissuerl.envs.scene import SceneConfig
from tissuerl.envs.task import TissueConfig

__all__ = ["PAPER", "UNREACHABLE", "register_builtin_tasks"]

#: The paper's simulated tissue, exactly as it has always been.
PAPER = TissueConfig()

#: The paper's tissue with the paper's kind of targets: each point's target is where it
#: settles for a wrist placement of its own, so two arms cannot always reach all four together
#: ("it is not always feasible to place the four tissue points at exactly their desired
#: positions using only two robot arms"); success is judged against each target's floor.
UNREACHABLE = dataclasses.replace(PAPER, target_draw="per_point")


def register_builtin_tasks() -> None:
    """Register the built-in tasks (done once, when ``tissuerl.envs`` is imported)."""
    register_task(
        "paper",
        config=PAPER,
        description="the paper's simulated tissue: 13 x 13 lattice, 90 px wrist squares",
    )
    register_task(
        "unreachable",
        config=UNREACHABLE,
        description="the paper's tissue, targets drawn per point (not always reachable), "
        "success judged against each target's floor",
    )


_ = SceneConfig  # the harder scenes below build on it
