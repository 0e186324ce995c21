"""Driving the simulated tissue for recordings: frames inside control periods, ground truth.

Recording needs what :class:`~tissuerl.envs.TissueEnv` does not expose: camera frames in the
middle of a control period (so a video can run at several frames per period, like a real
camera) and a renderer cheap enough for hundreds of frames. :class:`SimDriver` steps the same
physics as the env (same clipping, same servo target, same smoothstep gripper path, the same
``mj_step`` calls; only positions are recomputed for the frames in between, which changes no
state) over a :class:`~tissuerl.envs.TissueTask`.
"""

from __future__ import annotations

import numpy as np

from tissuerl.envs import TissueConfig, TissueTask
from tissuerl.envs.sim import TissueSim, step_period

__all__ = ["SimCamera", "SimDriver"]


class SimCamera:
    """A tissue's top-down camera in one look: :meth:`TissueSim.render` with ``fast`` bound.

    Args:
        sim: The simulated tissue.
        fast: The cheaper look (see :meth:`~tissuerl.envs.TissueSim.render`); False renders
            exactly like ``TissueEnv.render``.
    """

    def __init__(self, sim: TissueSim, *, fast: bool = True) -> None:
        self.sim = sim
        self.fast = fast

    def render(self) -> np.ndarray:
        """The current camera frame, ``[H, W, 3]`` uint8 RGB."""
        return self.sim.render(fast=self.fast)

    def close(self) -> None:
        """Frees the renderers (they belong to the sim)."""
        self.sim.close()


class SimDriver:
    """One simulated tissue stepped a control period at a time, with frames along the way.

    Args:
        config: Task configuration (``TissueConfig()`` by default).
        frames_per_period: Camera frames per control period; the video runs at
            ``frames_per_period / control_period`` fps of simulated time. Must divide the
            physics substeps of a period (100 by default: 1, 2, 4, 5, 10, ...).
        fast_render: The camera's cheaper look (see :class:`SimCamera`).

    Examples:
        >>> driver = SimDriver(frames_per_period=1)  # doctest: +SKIP
        >>> frames = driver.step(np.array([[5.0, 0.0], [0.0, -5.0]]))  # one frame per period
    """

    def __init__(
        self,
        config: TissueConfig | None = None,
        *,
        frames_per_period: int = 1,
        fast_render: bool = True,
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
        self.camera = SimCamera(self.task.sim, fast=fast_render)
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
        task = self.task
        action = np.asarray(action, np.float64).reshape(self.config.num_arms, 2)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"non-finite action {action.tolist()}")
        every = task.nsub // self.frames_per_period
        frames = []

        def take_frame(k: int) -> None:
            frames.append(self.camera.render())

        step_period(
            [self.sim],
            [task.command(action).mocap],
            task.nsub,
            on_substep=take_frame if render else None,
            substep_every=every,
        )
        self.steps += 1
        task.check_valid(f"step {self.steps}")
        return frames

    def close(self) -> None:
        """Frees the renderers."""
        self.camera.close()
        self.sim.close()
