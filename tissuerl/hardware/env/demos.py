"""Demonstrations recorded on the robot, and driving its wrists to image positions.

The robot (real, or ``python -m tissuerl.hardware.fake_raven``) records the demonstrations
itself: a scripted operator drives the wrists through :class:`RavenEnv` and the camera frames
are written by :class:`tissuerl.demos.DemoRecorder`, so they load like any demonstration.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from tissuerl.hardware.raven_env import RavenEnv
from tissuerl.hardware.robot import RavenConnectionError

__all__ = ["drive_to", "record_ros_demos"]


def _spread(
    start: np.ndarray, ws: np.ndarray, i: int, num: int, rng: np.random.Generator
) -> np.ndarray:
    """Demo ``i``'s turning point: arm ``a`` heads along ``2 pi (i + jitter) / num + a pi / 2``."""
    centre, half = ws.mean(axis=1), (ws[:, 1] - ws[:, 0]) / 2
    base = 2 * np.pi * (i + rng.uniform(-0.25, 0.25)) / max(num, 1)
    goal = np.empty_like(start)
    for a in range(len(start)):
        d = np.array([np.cos(base + a * np.pi / 2), np.sin(base + a * np.pi / 2)])
        goal[a] = centre[a] + rng.uniform(0.6, 0.9) * half[a] * d / np.abs(d).max()
    return goal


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
    workspace (directions as :func:`tissuerl.demos.spread_goals`) and back, at a drifting
    speed with tremor and hesitations, one :class:`RavenEnv` step per control period. The
    camera frame after each step is written by :class:`tissuerl.demos.DemoRecorder` (one frame
    per period), with the tracker's first-frame labels as the sidecar's layout.

    Args:
        env: the connected robot env.
        out_dir: folder for ``{prefix}_000.mkv`` and sidecars.
        num_demos: demonstrations.
        steps: control periods per demonstration.
        seed: operator randomness.
        speed_px: range of the wrist speed, pixels per period.
        tremor_px: hand noise, pixels (standard deviation).
        hesitate_prob: chance per step of a one-period stop.
        prefix: file name prefix.

    Returns:
        The video paths.
    """
    from tissuerl.demos import DemoRecorder
    from tissuerl.vision import default_color_classes

    out_dir = Path(out_dir)
    rng = np.random.default_rng(seed)
    cfg = env.config
    classes = default_color_classes(cfg.num_points, cfg.num_arms)
    ws = env.workspace_px.double().numpy()
    lo, hi = ws[:, 0] + 2.0, ws[:, 1] - 2.0
    paths = []
    home = env.reset()["robot_px"].double().numpy()
    for i in range(num_demos):
        obs = env.reset()
        start = obs["robot_px"].double().numpy()
        goal = _spread(start, ws, i, num_demos, rng)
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
        speed = rng.uniform(*speed_px)
        with recorder:
            recorder.write(env.camera.frame.image)
            for k in range(steps):
                wrist = env.camera.result.positions["robot"].astype(np.float64)
                aim = goal if k < steps // 2 else start
                if rng.random() < hesitate_prob:
                    move = np.zeros_like(wrist)
                else:
                    speed = float(
                        np.clip(speed + rng.normal(0, 0.25 * np.ptp(speed_px)), *speed_px)
                    )
                    delta = aim - wrist
                    norm = np.linalg.norm(delta, axis=1, keepdims=True)
                    move = delta * np.minimum(1.0, speed / np.maximum(norm, 1e-9))
                    move = move + rng.normal(0.0, tremor_px, move.shape)
                move = np.clip(wrist + move, lo, hi) - wrist
                move = np.clip(move, -cfg.max_step_px, cfg.max_step_px)
                _checked_step(env, move, f"recording {path.name}")
                recorder.write(env.camera.frame.image)
        paths.append(path)
        print(f"robot demonstration {path.name}: {steps} periods", file=sys.stderr)
    # the task starts where the demonstrations did, not wherever the last one ended
    drive_to(env, home, 3, "returning after the demonstrations")
    return paths


def drive_to(
    env: RavenEnv, goal_px: np.ndarray, settle_steps: int, during: str, max_steps: int = 40
) -> None:
    """Step the wrists straight to ``goal_px`` (pixels ``[A, 2]``), then hold still."""
    bound = env.config.max_step_px
    for _ in range(max_steps):
        wrist = env.camera.result.positions["robot"].astype(np.float64)
        if np.abs(goal_px - wrist).max() < 0.5:
            break
        _checked_step(env, np.clip(goal_px - wrist, -bound, bound), during)
    for _ in range(settle_steps):
        _checked_step(env, np.zeros_like(goal_px), during)


def _checked_step(env: RavenEnv, action: np.ndarray, during: str) -> None:
    """One env step of ``action`` (pixels ``[A, 2]``); raise when the episode was cut short."""
    from tensordict import TensorDict

    td = TensorDict({"action": torch.as_tensor(action, dtype=torch.float32)}, batch_size=())
    out = env.step(td)
    if bool(out["next", "truncated"]) and env._steps < env.config.max_steps:
        raise RavenConnectionError(
            f"tracking lost while {during}: the robot holds; check the camera and the markers "
            f"(safety events: {env.link.events[-3:]})"
        )
