"""The fake Raven's world with the 3-D tissue in the loop (``--world sim --task tissue3d``).

The arm positions (microns, each arm in its own base frame) move the MuJoCo grippers of
:class:`tissuerl.envs.task3d.Tissue3DTask` through a fixed map to world metres, in x, y
**and z**: an arm's +z raises its gripper (towards the stereo camera), so the robot's z
increments lift and lower the tissue. The physics advances with each camera frame by the
wall-clock time since the last one (MuJoCo renders both views at 10-20 pairs per second on a
CPU, slower than a camera's 30 Hz, and the sheet must still move in real time). Both views
are MuJoCo's own renders (the fast look of :meth:`~tissuerl.envs.sim3d.TissueSim3D.render`:
spring tendons hidden, markers exact); markers are the simulator's exact positions in
millimetres in the left camera's OpenCV frame (:data:`tissuerl.frames.CAMERA`).
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from tissuerl.hardware.fake.world import hide_markers, marker_names

__all__ = ["SimWorld3D"]


class SimWorld3D:
    """Arm microns -> simulated 3-D grippers; markers in mm and both stereo views.

    A :class:`~tissuerl.hardware.fake.world.StereoWorld`.

    Args:
        config: a :class:`tissuerl.envs.task3d.Tissue3DConfig` (the ``tissue3d`` task's if
            None).
        home_um: each arm's position at the grasp point (the task's rest), microns ``[A][3]``.

    Examples:
        >>> world = SimWorld3D()  # doctest: +SKIP
        >>> pos = world.home_um + [[0, 0, 2000.0], [0, 0, 0]]  # arm 0 up 2 mm  # doctest: +SKIP
        >>> world.advance(pos, dt_s=0.5)  # doctest: +SKIP
        >>> world.markers().shape  # doctest: +SKIP
        (6, 3)
    """

    #: The node advances this world by the wall-clock time between camera frames.
    advance_by_clock = True

    def __init__(
        self,
        config: object | None = None,
        *,
        home_um: tuple[tuple[float, ...], ...] = ((-30_000.0, 12_000.0, -80_000.0),) * 2,
    ) -> None:
        from tissuerl.envs.task3d import Tissue3DConfig, Tissue3DTask

        self.task = Tissue3DTask(config if config is not None else Tissue3DConfig())
        self.sim = self.task.sim
        self.num_arms = len(self.sim.mocap_pos())
        self.num_points = len(self.sim.tissue_mm())
        self.home_um = np.asarray(home_um, dtype=np.float64)[: self.num_arms]
        self.rest_wrist_mm = self.sim.wrist_mm()
        self._rest_wrist_xyz = self.sim.wrist_xyz()
        # Each arm's base frame in the world (z up): arm 1 faces arm 0 (turned half a turn
        # about z), as the two arms of a Raven stand on either side of the table.
        frames = np.zeros((self.num_arms, 3, 3))
        for a in range(self.num_arms):
            flip = -1.0 if a % 2 else 1.0
            frames[a] = np.diag([flip, flip, 1.0])
        self.frames = frames
        #: the task's wrist boxes, mm ``[A, 2, 3]`` (camera frame)
        self.workspace_mm = self.task.workspace_mm
        model = self.sim.model
        self._marker_geoms = [model.geom(f"wrist_marker{a}").id for a in range(self.num_arms)]
        self._marker_geoms += [model.geom(f"tissue_marker{p}").id for p in range(self.num_points)]

    def close(self) -> None:
        """Free the renderer."""
        self.sim.close()

    def wrist_mm(self, pos_um: np.ndarray) -> np.ndarray:
        """Where the wrist markers are once the grippers reach ``pos_um`` (microns ``[A, 3]``),
        mm ``[A, 3]`` in the left camera's frame (the support may stop a gripper short)."""
        d = (np.asarray(pos_um, dtype=np.float64) - self.home_um) * 1e-6
        return self.sim.to_camera_mm(self._rest_wrist_xyz + np.einsum("aij,aj->ai", self.frames, d))

    def advance(self, pos_um: np.ndarray, dt_s: float) -> None:
        """Move the grippers to ``pos_um`` over ``dt_s`` seconds of simulated physics (a
        target that would put the jaws into the support stops on its surface).

        Raises:
            tissuerl.envs.TissueSimulationError: the physics diverged.
        """
        self.sim.move_wrists(self.wrist_mm(pos_um), dt_s)

    def markers(
        self, pos_um: np.ndarray | None = None, occluded: Collection[str] = ()
    ) -> np.ndarray:
        """Simulated wrists then tissue points, mm ``[A + P, 3]`` (camera frame), NaN where
        occluded."""
        markers = np.concatenate([self.sim.wrist_mm(), self.sim.tissue_mm()])
        return hide_markers(markers, self.marker_names(), occluded)

    def marker_names(self) -> list[str]:
        """Names of the markers in the order of :meth:`markers`."""
        return marker_names(self.num_arms, self.num_points)

    def render_pair(
        self, pos_um: np.ndarray | None = None, occluded: Collection[str] = ()
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both views of the simulated state, ``(left, right)`` RGB uint8 ``[H, W, 3]``;
        occluded markers are not drawn (their spheres made transparent for the render)."""
        rgba = self.sim.model.geom_rgba
        names = self.marker_names()
        hidden = [g for g, n in zip(self._marker_geoms, names, strict=True) if n in occluded]
        alpha = rgba[hidden, 3].copy()
        rgba[hidden, 3] = 0.0
        try:
            return self.sim.render_pair(fast=True)
        finally:
            rgba[hidden, 3] = alpha
