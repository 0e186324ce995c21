"""Driving the simulated tissue for recordings: frames inside control periods, ground truth.

Recording needs what :class:`~tissuerl.envs.TissueEnv` does not expose: camera frames in the
middle of a control period (so a video can run at several frames per period, like a real
camera) and a renderer cheap enough for hundreds of frames. :class:`SimDriver` steps the same
physics as the env (same clipping, same servo target, same smoothstep gripper path, the same
``mj_step`` calls; only positions are recomputed for the frames in between, which changes no
state) over a :class:`~tissuerl.envs.TissueTask`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tissuerl.envs import TissueConfig, TissueSimulationError, TissueTask
from tissuerl.envs.sim import TissueSim

__all__ = ["SimCamera", "SimDriver"]


class SimCamera:
    """Renders a tissue's top-down camera, optionally without the spring lattice.

    MuJoCo draws the lattice's ~570 spring tendons as capsules, which costs ~1-3 s a frame in
    software OpenGL on this kind of machine; with ``springs=False`` (default) they are hidden
    and a frame takes ~0.1 s. The tissue nodes, the green tissue markers, the grippers and the
    blue wrist markers are drawn as in the env's own render, so the markers (all that the
    tracker uses) look the same.

    Args:
        sim: The simulated tissue.
        springs: Draw the spring tendons too (slow, the env's exact look).
    """

    def __init__(self, sim: TissueSim, *, springs: bool = False) -> None:
        self.sim = sim
        self.springs = springs
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = springs

    def render(self) -> np.ndarray:
        """The current camera frame, ``[H, W, 3]`` uint8 RGB."""
        if self._renderer is None:
            s = self.sim.scene
            self._renderer = mujoco.Renderer(self.sim.model, s.image_height, s.image_width)
        self._renderer.update_scene(self.sim.data, camera="top", scene_option=self._option)
        return self._renderer.render()

    def close(self) -> None:
        """Frees the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class SimDriver:
    """One simulated tissue stepped a control period at a time, with frames along the way.

    Args:
        config: Task configuration (``TissueConfig()`` by default).
        frames_per_period: Camera frames per control period; the video runs at
            ``frames_per_period / control_period`` fps of simulated time. Must divide the
            physics substeps of a period (100 by default: 1, 2, 4, 5, 10, ...).
        springs: Render the spring tendons (see :class:`SimCamera`).

    Examples:
        >>> driver = SimDriver(frames_per_period=1)  # doctest: +SKIP
        >>> frames = driver.step(np.array([[5.0, 0.0], [0.0, -5.0]]))  # one frame per period
    """

    def __init__(
        self,
        config: TissueConfig | None = None,
        *,
        frames_per_period: int = 1,
        springs: bool = False,
    ) -> None:
        self.config = config if config is not None else TissueConfig()
        self.task = TissueTask(self.config)
        nsub = self.task.nsub
        if frames_per_period < 1 or nsub % frames_per_period:
            raise ValueError(
                f"frames_per_period must divide the {nsub} physics steps of a control period, "
                f"got {frames_per_period}"
            )
        self.frames_per_period = int(frames_per_period)
        self.camera = SimCamera(self.task.sim, springs=springs)
        self.steps = 0

    @property
    def sim(self) -> TissueSim:
        """The simulated tissue."""
        return self.task.sim

    @property
    def fps(self) -> float:
        """Frame rate of the recording, frames per second of simulated time."""
        return self.frames_per_period / self.config.control_period

    def tissue_px(self) -> np.ndarray:
        """Exact tissue-point pixels ``[P, 2]``."""
        return self.sim.tissue_px()

    def wrist_px(self) -> np.ndarray:
        """Exact wrist pixels ``[A, 2]``."""
        return self.sim.wrist_px()

    def reset(self, wrist_px: np.ndarray | None = None) -> None:
        """The tissue at rest, or settled with the wrists at ``wrist_px`` (``[A, 2]`` pixels)."""
        self.sim.reset()
        if wrist_px is not None:
            self.task.settle_at(np.asarray(wrist_px, np.float64))
        self.steps = 0

    def render(self) -> np.ndarray:
        """The current camera frame."""
        return self.camera.render()

    def step(self, action: np.ndarray, *, render: bool = True) -> list[np.ndarray]:
        """Moves the wrists by ``action`` (``[A, 2]`` pixels) over one control period.

        The action is bounded to ``max_step_px`` and the desired wrist positions clipped to
        the workspace, exactly as :class:`~tissuerl.envs.TissueEnv` does.

        Returns:
            The ``frames_per_period`` frames taken during the period (the last one at its
            end), or an empty list with ``render=False``.
        """
        task, sim = self.task, self.sim
        action = np.asarray(action, np.float64).reshape(self.config.num_arms, 2)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"non-finite action {action.tolist()}")
        bound = self.config.max_step_px
        want, _ = task.clip_to_workspace(sim.wrist_px() + np.clip(action, -bound, bound))
        path = sim.gripper_path(sim.wrist_mocap_for_px(want), task.nsub)
        every = task.nsub // self.frames_per_period
        frames = []
        m, d = sim.model, sim.data
        for k in range(task.nsub):
            d.mocap_pos[:] = path[k].reshape(-1, 3)
            mujoco.mj_step(m, d)
            if (k + 1) % every == 0 and (render or k + 1 == task.nsub):
                mujoco.mj_kinematics(m, d)  # positions of the current state, for the frame
                if render:
                    frames.append(self.camera.render())
        self.steps += 1
        if not np.all(np.isfinite(d.qpos)) or sim.min_area_ratio() <= self.config.min_area_ratio:
            raise TissueSimulationError(
                f"the tissue became invalid at step {self.steps} (diverged or folded over)"
            )
        return frames

    def close(self) -> None:
        """Frees the renderers."""
        self.camera.close()
        self.sim.close()
