"""Demonstrations recorded on the robot, and driving its wrists to image positions.

The robot (real, or ``python -m tissuerl.hardware.fake``) records the demonstrations itself:
the scripted operator of the simulated demonstrations (:class:`tissuerl.demos.ScriptedOperator`,
turning points from :func:`tissuerl.demos.spread_goals`) drives the wrists through
:class:`RavenEnv` and the camera frames are written by :class:`tissuerl.demos.DemoRecorder`, so
they load like any demonstration.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tissuerl.hardware.env.raven_env import RavenEnv

if TYPE_CHECKING:
    from tissuerl.demos import DemoRecorder, ScriptedOperator

__all__ = ["drive_to", "record_ros_demos"]


def record_ros_demos(
    env: RavenEnv,
    out_dir: str | Path,
    *,
    num_demos: int = 3,
    steps: int = 40,
    seed: int = 0,
    speed_px: tuple[float, float] = (2.0, 5.0),
    tremor_px: float = 0.4,
    hesitate_prob: float = 0.1,
    prefix: str = "robot_demo",
) -> list[Path]:
    """Record demonstrations on the robot: a scripted operator, seen by the camera topic.

    Demo ``i`` takes the wrists from where they are towards a turning point spread over the
    workspace (the goals of :func:`tissuerl.demos.spread_goals`) and back, at a drifting
    speed with tremor and hesitations (:class:`tissuerl.demos.ScriptedOperator`), one
    :class:`RavenEnv` step per control period. The camera frame after each step is written by
    :class:`tissuerl.demos.DemoRecorder` (one frame per period), with the tracker's first-frame
    labels as the sidecar's layout.

    Args:
        env: the connected robot env.
        out_dir: folder for ``{prefix}_000.mkv`` and sidecars.
        num_demos: demonstrations.
        steps: control periods per demonstration.
        seed: operator randomness.
        speed_px: range of the wrist speed, pixels per period.
        tremor_px: hand noise, pixels (standard deviation).
        hesitate_prob: chance per step of starting a hesitation (1 to 3 periods still).
        prefix: file name prefix.

    Returns:
        The video paths.
    """
    from tissuerl.demos import DemoRecorder, ScriptedConfig, ScriptedOperator, spread_goals
    from tissuerl.vision import default_color_classes

    out_dir = Path(out_dir)
    rng = np.random.default_rng(seed)
    cfg = env.config
    classes = default_color_classes(cfg.num_points, cfg.num_arms)
    ws = env.workspace_px.double().numpy()
    style = ScriptedConfig(speed_px=speed_px, tremor_px=tremor_px, hesitate_prob=hesitate_prob)
    operator = ScriptedOperator(style, rng)
    goals = [goal for _, goal in spread_goals(ws, num_demos, rng)]
    paths = []
    home = env.reset()["robot_px"].double().numpy()
    for i, goal in enumerate(goals):
        obs = env.reset()
        path = out_dir / f"{prefix}_{i:03d}.mkv"
        recorder = DemoRecorder(
            path,
            fps=1.0 / cfg.control_period,
            control_period=cfg.control_period,
            classes=classes,
            layout={"tissue": obs["tissue_px"].numpy(), "robot": obs["robot_px"].numpy()},
            source="ros-camera",
            extra={"seed": seed, "turning_point_px": goal.tolist(), "steps": steps},
        )
        with recorder:
            _operate(env, operator, recorder, goal, steps, f"recording {path.name}")
        paths.append(path)
        print(f"robot demonstration {path.name}: {steps} periods", file=sys.stderr)
    # the task starts where the demonstrations did, not wherever the last one ended
    drive_to(env, home, 3, "returning after the demonstrations")
    return paths


def _operate(
    env: RavenEnv,
    operator: ScriptedOperator,
    recorder: DemoRecorder,
    goal: np.ndarray,
    steps: int,
    during: str,
) -> None:
    """One demonstration: ``steps`` periods out to ``goal`` (pixels ``[A, 2]``) and back."""
    cfg = env.config
    ws = env.workspace_px.double().numpy()
    lo, hi = ws[:, 0] + 2.0, ws[:, 1] - 2.0
    start = env.camera.result.positions["robot"].astype(np.float64)
    operator.start()
    recorder.write(env.camera.frame.image)
    for k in range(steps):
        wrist = env.camera.result.positions["robot"].astype(np.float64)
        aim = goal if k < steps // 2 else start
        move = operator.move(aim - wrist)
        move = np.clip(wrist + move, lo, hi) - wrist
        env.checked_step(np.clip(move, -cfg.max_step_px, cfg.max_step_px), during)
        recorder.write(env.camera.frame.image)


def drive_to(
    env: RavenEnv, goal_px: np.ndarray, settle_steps: int, during: str, max_steps: int = 40
) -> None:
    """Step the wrists straight to ``goal_px`` (pixels ``[A, 2]``), then hold still
    (:meth:`RavenEnv.drive_to`, which raises :class:`RavenTrackingLost` on a lost track)."""
    env.drive_to(goal_px, settle_steps=settle_steps, during=during, max_steps=max_steps)
