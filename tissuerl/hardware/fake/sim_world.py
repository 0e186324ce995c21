"""The fake Raven's world with the simulated tissue in the loop (``--world sim``).

The arm positions (microns, each arm in its own base frame) move the MuJoCo grippers of
:class:`tissuerl.envs.TissueTask` through a fixed map to world metres; the physics advances
with each camera frame; markers are the simulator's exact projections. The image is drawn
from the simulated state (its lattice nodes and markers) by
:func:`tissuerl.vision.synthetic.render_scene`: MuJoCo's own renderer runs at about 0.5 frames
per second on a CPU-only machine, too slow for a 30 Hz camera, so it is used only with
``render="mujoco"``.
"""

from __future__ import annotations

import time
from collections.abc import Collection

import numpy as np

from tissuerl.hardware.fake.world import hide_markers, marker_names
from tissuerl.vision.synthetic import render_scene

__all__ = ["SimWorld"]


class SimWorld:
    """Arm microns -> simulated grippers; simulated markers and camera image (a :class:`World`).

    Args:
        config: a :class:`tissuerl.envs.TissueConfig` (default task if None).
        render: ``"raster"`` (OpenCV drawing of the simulated state, fast) or ``"mujoco"``.
        home_um: each arm's position at the grasp point, microns ``[A][3]``.

    Examples:
        >>> world = SimWorld()  # doctest: +SKIP
        >>> pos = world.home_um + [[1000.0, 0, 0], [0, 0, 0]]  # microns  # doctest: +SKIP
        >>> world.advance(pos, dt_s=1 / 30)  # doctest: +SKIP
        >>> world.markers().shape  # doctest: +SKIP
        (6, 2)
    """

    def __init__(
        self,
        config: object | None = None,
        *,
        render: str = "raster",
        home_um: tuple[tuple[float, ...], ...] = ((-30_000.0, 12_000.0, -80_000.0),) * 2,
    ) -> None:
        from tissuerl.envs import TissueConfig
        from tissuerl.envs.task import TissueTask

        if render not in ("raster", "mujoco"):
            raise ValueError(f"render must be 'raster' or 'mujoco', got {render!r}")
        self.task = TissueTask(config if config is not None else TissueConfig())
        self.sim = self.task.sim
        self.render_mode = render
        self.num_arms = len(self.sim.mocap_pos())
        self.num_points = len(self.sim.tissue_px())
        self.home_um = np.asarray(home_um, dtype=np.float64)[: self.num_arms]
        self.rest_mocap = self.sim.mocap_pos()
        self.wrist_height = self.sim.wrist_xyz()[:, 2] - self.rest_mocap[:, 2]
        # Each arm's base frame in the world: arm 1 faces arm 0 (x mirrored). The sheet is
        # planar (nodes slide in x and y), so the arms' z does not move the grippers.
        frames = np.zeros((self.num_arms, 3, 3))
        for a in range(self.num_arms):
            frames[a, 0, 0] = -1.0 if a % 2 else 1.0
            frames[a, 1, 1] = 1.0
        self.frames = frames
        self.workspace_px = self.task.workspace_px
        self._plane_z = float(self.sim.tissue_xyz()[:, 2].mean())
        # Step on mujoco.rollout's native thread: it releases the GIL, so the fake node's 1 kHz
        # state loop keeps its rate while the physics runs (a Python mj_step loop starves it).
        import mujoco
        import mujoco.rollout

        self._pool = mujoco.rollout.Rollout(nthread=1)
        self._thread_data = [mujoco.MjData(self.sim.model)]

    def close(self) -> None:
        """Free the physics thread and the renderer."""
        self._pool.close()
        self.sim.close()

    def mocap_for(self, pos_um: np.ndarray) -> np.ndarray:
        """Gripper world positions, metres ``[A, 3]``, for arm positions in microns ``[A, 3]``."""
        d = (np.asarray(pos_um, dtype=np.float64) - self.home_um) * 1e-6
        return self.rest_mocap + np.einsum("aij,aj->ai", self.frames, d)

    def wrist_px(self, pos_um: np.ndarray) -> np.ndarray:
        """Where the wrist markers are once the grippers reach ``pos_um``, pixels ``[A, 2]``."""
        xyz = self.mocap_for(pos_um)
        xyz[:, 2] += self.wrist_height
        return self.sim.camera.project(xyz)

    def advance(self, pos_um: np.ndarray, dt_s: float, chunk_steps: int = 4) -> None:
        """Move the grippers to ``pos_um`` over ``dt_s`` seconds of simulated physics.

        The physics runs in chunks of ``chunk_steps`` steps on mujoco.rollout's native thread
        so that the fake node's 1 kHz state loop gets the GIL between chunks.
        """
        from tissuerl.envs.sim import step_period

        nsub = self.sim.substeps(dt_s)
        start, end = self.sim.mocap_pos(), self.mocap_for(pos_um)
        done = 0
        while done < nsub:
            n = min(chunk_steps, nsub - done)
            done += n
            target = start + (end - start) * (done / nsub)
            step_period([self.sim], [target], n, self._pool, self._thread_data)
            time.sleep(0)  # yield the GIL

    def markers(
        self, pos_um: np.ndarray | None = None, occluded: Collection[str] = ()
    ) -> np.ndarray:
        """Simulated wrists then tissue points, pixels ``[A + P, 2]``, NaN where occluded."""
        markers = np.concatenate([self.sim.wrist_px(), self.sim.tissue_px()])
        return hide_markers(markers, self.marker_names(), occluded)

    def marker_names(self) -> list[str]:
        """Names of the markers in the order of :meth:`markers`."""
        return marker_names(self.num_arms, self.num_points)

    def render(
        self, pos_um: np.ndarray | None = None, occluded: Collection[str] = ()
    ) -> np.ndarray:
        """Camera image of the simulated state, RGB uint8 ``[H, W, 3]``."""
        if self.render_mode == "mujoco":
            if occluded:
                raise ValueError("occlusion is only drawn by the raster renderer")
            return self.sim.render()
        cam = self.sim.camera
        xy = self.sim.node_xy()
        nodes = cam.project(np.c_[xy, np.full(len(xy), self._plane_z)])
        nx, ny = self.sim.scene.nodes
        shown = self.markers(None, occluded)
        return render_scene(
            shown[self.num_arms :],
            shown[: self.num_arms],
            size=(cam.width, cam.height),
            sheet_px=nodes.reshape(ny, nx, 2),
        )
