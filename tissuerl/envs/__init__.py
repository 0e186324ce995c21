"""TorchRL environments: the simulated tissue task (the Raven robot lives in ``tissuerl.hardware``).

Importing this package loads MuJoCo and dm_control (not at ``import tissuerl``). Offscreen
rendering defaults to EGL (``MUJOCO_GL=egl``) unless the variable is already set.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from tissuerl.envs.camera import PinholeCamera  # noqa: E402
from tissuerl.envs.scene import SceneConfig, build_scene  # noqa: E402
from tissuerl.envs.sim import TissueSim, TissueSimulationError  # noqa: E402
from tissuerl.envs.task import TissueConfig, TissueTask  # noqa: E402
from tissuerl.envs.tissue_env import TissueEnv  # noqa: E402

__all__ = [
    "PinholeCamera",
    "SceneConfig",
    "TissueConfig",
    "TissueEnv",
    "TissueSim",
    "TissueSimulationError",
    "TissueTask",
    "build_scene",
]
