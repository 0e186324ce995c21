"""TorchRL environments: the task contract, its simulated and kinematic backends, named tasks.

:class:`TaskEnv` owns what every backend shares (specs, reward, episode end, action bound and
workspace clip, reachable targets, the vision option); :class:`TissueEnv` (MuJoCo) and
:class:`KinematicEnv` (a linear toy) are backends of it, as is ``tissuerl.hardware.RavenEnv``
(the robot). :class:`TissueSim3D` is the physics of the 3-D task (a sheet under gravity on a
support, seen by a stereo camera). Named tasks: :func:`make`, :func:`list_tasks`,
:func:`register_task`; the built-in suite is :mod:`tissuerl.envs.suite` (``docs/tasks.md`` has
its difficulty cards), and :mod:`tissuerl.envs.floor` finds the best error reachable for a
target.

Importing this package loads MuJoCo and dm_control (not at ``import tissuerl``). Offscreen
rendering defaults to EGL (``MUJOCO_GL=egl``) unless the variable is already set.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from tissuerl.envs.camera import PinholeCamera  # noqa: E402
from tissuerl.envs.contract import OBS_SOURCES, TaskEnv  # noqa: E402
from tissuerl.envs.kinematic import KinematicConfig, KinematicEnv  # noqa: E402
from tissuerl.envs.registry import (  # noqa: E402
    TaskEntry,
    UnknownTaskError,
    list_tasks,
    make,
    register_task,
    task_entry,
)
from tissuerl.envs.scene import SceneConfig, build_scene  # noqa: E402
from tissuerl.envs.scene3d import Scene3DConfig, build_scene3d  # noqa: E402
from tissuerl.envs.sim import TissueSim, TissueSimulationError  # noqa: E402
from tissuerl.envs.sim3d import TissueSim3D  # noqa: E402
from tissuerl.envs.spec import TaskSpec, bound_and_clip  # noqa: E402
from tissuerl.envs.task import TissueConfig, TissueTask  # noqa: E402
from tissuerl.envs.tissue_env import TissueEnv  # noqa: E402

__all__ = [
    "OBS_SOURCES",
    "KinematicConfig",
    "KinematicEnv",
    "PinholeCamera",
    "Scene3DConfig",
    "SceneConfig",
    "TaskEntry",
    "TaskEnv",
    "TaskSpec",
    "TissueConfig",
    "TissueEnv",
    "TissueSim",
    "TissueSim3D",
    "TissueSimulationError",
    "TissueTask",
    "UnknownTaskError",
    "bound_and_clip",
    "build_scene",
    "build_scene3d",
    "list_tasks",
    "make",
    "register_task",
    "task_entry",
]
