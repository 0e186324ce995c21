"""The 3-D tissue task: configuration, workspace boxes and reachable targets, in millimetres.

The "task" layer over a :class:`~tissuerl.envs.sim3d.TissueSim3D` (the 2-D task's is
:mod:`tissuerl.envs.task`): positions are millimetres in the left camera's OpenCV frame
(:data:`~tissuerl.frames.CAMERA`: x right, y down, z forward along the optical axis, so -z
lifts the tissue towards a camera looking down on it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tissuerl.envs.scene3d import Scene3DConfig
from tissuerl.envs.sim3d import TissueSim3D
from tissuerl.frames import CAMERA, Frame
from tissuerl.planners.schedule import StepSchedule

__all__ = ["Tissue3DConfig", "Tissue3DTask"]


@dataclasses.dataclass(frozen=True)
class Tissue3DConfig:
    """Everything that defines the simulated 3-D task; its defaults are the task's.

    The paper's thresholds and steps are in pixels at its camera; here they are the same
    physical sizes, at the paper task's scale on the sheet (3.48 px per mm,
    :mod:`tissuerl.envs.suite`): success below 4 mm² (50 px², 1 mm RMS per point), the step
    schedule 1.5 / 0.6 / 0.3 mm (5 / 2 / 1 px) above 12 and 6 mm² (150 and 70 px²),
    :attr:`step_schedule`. In the stereo camera (about 4.9 px per mm at 120 mm) 4 mm² is
    about 94 px² in each view. The sheet slides on a wet serosa-like support (friction 0.1):
    a dry one's 0.3 leaves more of each move's history in the tissue.

    Args:
        scene: the physical scene (sheet, support, grippers, markers, stereo camera).
        control_period: seconds of simulated time per env step (the paper's 0.5 s).
        max_step_mm: bound on each coordinate of a wrist's commanded displacement per step, mm.
        workspace_half_mm: half sides ``(x, y, z)`` of each wrist's box around its rest
            position, mm (camera frame).
        lift_mm: how far above its rest position (towards the camera, -z) a wrist may go, mm;
            the box spans ``rest_z - lift_mm`` to ``rest_z + workspace_half_mm[2]``.
        success_mm2: the episode terminates below this total error, mm².
        max_steps: the episode is truncated after this many steps.
        target_settle_periods: control periods the scratch physics settles before a sampled
            target is recorded.
        target_lift_mm: ``None``: sampled targets come from wrist placements uniform in the
            boxes; ``(low, high)``: their wrists are also lifted by ``low`` to ``high`` mm
            above rest (targets that need lifting).
    """

    scene: Scene3DConfig = Scene3DConfig(friction=0.1)
    control_period: float = 0.5
    max_step_mm: float = 2.0
    workspace_half_mm: tuple[float, float, float] = (10.0, 10.0, 3.0)
    lift_mm: float = 12.0
    success_mm2: float = 4.0
    max_steps: int = 1000
    target_settle_periods: int = 3
    target_lift_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.max_step_mm <= 0 or self.success_mm2 <= 0 or self.control_period <= 0:
            raise ValueError("Tissue3DConfig: max_step_mm, success_mm2, control_period must be > 0")
        if len(self.workspace_half_mm) != 3 or min(self.workspace_half_mm) < 0:
            raise ValueError(
                f"Tissue3DConfig.workspace_half_mm must be three half sides >= 0 (x, y, z), got "
                f"{self.workspace_half_mm}"
            )
        if self.lift_mm < 0:
            raise ValueError(f"Tissue3DConfig.lift_mm must be >= 0, got {self.lift_mm}")
        if self.target_lift_mm is not None:
            low, high = self.target_lift_mm
            if not 0 <= low <= high <= self.lift_mm:
                raise ValueError(
                    f"Tissue3DConfig.target_lift_mm must satisfy 0 <= low <= high <= lift_mm "
                    f"({self.lift_mm}), got {self.target_lift_mm}"
                )
        if self.max_steps < 1:
            raise ValueError(f"Tissue3DConfig.max_steps must be >= 1, got {self.max_steps}")

    def workspace_around(self, wrist_mm: np.ndarray) -> np.ndarray:
        """Each wrist's box around its rest position ``[A, 3]`` (mm, camera frame): per arm
        ``[lower corner, upper corner]``, ``[A, 2, 3]``, ``workspace_half_mm`` to each side and
        from ``lift_mm`` towards the camera (-z) to ``workspace_half_mm[2]`` away from it."""
        rest = np.asarray(wrist_mm, dtype=np.float64)
        half = np.asarray(self.workspace_half_mm, dtype=np.float64)
        low = rest - half
        low[:, 2] = rest[:, 2] - self.lift_mm  # -z: towards the camera
        return np.stack([low, rest + half], axis=1)

    # -- what the task contract reads (TaskSpec.of): its names, in this frame's units --------
    @property
    def frame(self) -> Frame:
        """The camera frame: millimetres, seven moves per arm."""
        return CAMERA

    @property
    def step_schedule(self) -> StepSchedule:
        """The paper's schedule in millimetres: 1.5 / 0.6 / 0.3 mm above 12 / 6 mm²."""
        return StepSchedule(thresholds_px2=(12.0, 6.0), steps_px=(1.5, 0.6, 0.3))

    @property
    def num_points(self) -> int:
        return len(self.scene.tissue_uv)

    @property
    def num_arms(self) -> int:
        return len(self.scene.grasp_uv)

    @property
    def max_step_px(self) -> float:
        """The contract's action bound, in this frame's unit: ``max_step_mm``."""
        return self.max_step_mm

    @property
    def success_px2(self) -> float:
        """The contract's success threshold, in this frame's unit: ``success_mm2``."""
        return self.success_mm2

    @property
    def image_width(self) -> int:
        return self.scene.image_width

    @property
    def image_height(self) -> int:
        return self.scene.image_height


class Tissue3DTask:
    """Episode logic over one simulated 3-D tissue.

    Args:
        config: the task configuration.
    """

    def __init__(self, config: Tissue3DConfig) -> None:
        self.config = config
        self.sim = TissueSim3D(config.scene)
        self.rest_wrist_mm = self.sim.wrist_mm()
        self.rest_tissue_mm = self.sim.tissue_mm()

    @property
    def workspace_mm(self) -> np.ndarray:
        """Per-arm boxes ``[A, 2, 3]`` = ``[lower corner, upper corner]``, mm, camera frame
        (:meth:`Tissue3DConfig.workspace_around` the rest wrists)."""
        return self.config.workspace_around(self.rest_wrist_mm)

    def initialize_episode(self, random_state: np.random.Generator) -> None:
        """Put the tissue in its starting state: at rest on the support."""
        del random_state  # no per-episode randomisation yet: every episode starts at rest
        self.sim.reset()

    def settle_at(self, wrist_mm: np.ndarray) -> None:
        """Drive the wrists to ``wrist_mm`` over one period, then hold them while it settles."""
        ws = self.workspace_mm
        wrist_mm = np.clip(wrist_mm, ws[:, 0], ws[:, 1])
        for _ in range(1 + self.config.target_settle_periods):
            self.sim.move_wrists(wrist_mm, self.config.control_period)

    def settled_tissue(self, wrist_mm: np.ndarray) -> np.ndarray:
        """Where the tissue points settle with the wrists held at ``wrist_mm`` ``[A, 3]``,
        from rest; the episode's own state is saved first and restored after.

        Returns:
            Tissue-point positions ``[P, 3]``, mm.
        """
        saved = self.sim.get_state()
        try:
            self.sim.reset()
            self.settle_at(wrist_mm)
            return self.sim.tissue_mm()
        finally:
            self.sim.set_state(saved)

    def target_placement(self, random_state: np.random.Generator, margin: float) -> np.ndarray:
        """A random wrist placement ``[A, 3]`` for a target: uniform in the boxes, and lifted
        by ``target_lift_mm`` when the task asks for targets that need lifting."""
        ws = self.workspace_mm
        placement = random_state.uniform(ws[:, 0] + margin, ws[:, 1] - margin)
        if self.config.target_lift_mm is not None:
            low, high = self.config.target_lift_mm
            lift = random_state.uniform(low, high, size=len(placement))
            placement[:, 2] = self.rest_wrist_mm[:, 2] - lift
        return placement
