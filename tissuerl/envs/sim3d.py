"""One simulated 3-D tissue: compiled physics, stereo cameras, named quantities, stepping.

The "physics" layer of the 3-D task, as :mod:`tissuerl.envs.sim` is for the planar one: it
knows where the markers and grippers are, in the world and in the left camera's frame, and how
to move the grippers without driving them into the support, but nothing about targets,
rewards or episodes, nor TorchRL.

Camera frame: positions ``*_mm`` are in the left camera's OpenCV frame, millimetres (x right,
y down in the image, z the depth along the optical axis), the frame a stereo reconstruction
from the left view gives; ``*_xyz`` are world metres (z up, the support top at z = 0).
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
from dm_control import mjcf

from tissuerl.envs.camera import PinholeCamera
from tissuerl.envs.scene3d import STEREO_VIEWS, Scene3DConfig, build_scene3d
from tissuerl.envs.scene_config import node_name
from tissuerl.envs.sim import TissueSimulationError, _took_bad_step

__all__ = ["TissueSim3D", "scene3d_xml", "stereo_cameras"]

# INTEGRATION is everything that affects the future: physics plus the mocap poses.
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_SLACK_M = 1e-9


@functools.lru_cache(maxsize=32)
def scene3d_xml(scene: Scene3DConfig) -> str:
    """The MJCF text of a 3-D scene, cached (dm_control's XML generation is the slow part)."""
    return build_scene3d(scene).to_xml_string()


@functools.lru_cache(maxsize=32)
def _settled_state(scene: Scene3DConfig) -> np.ndarray:
    """The state after the flat sheet settled for ``scene.settle_s`` under gravity, grippers
    held at their grasp points, with the clock at 0; read-only (cached per scene)."""
    model = mujoco.MjModel.from_xml_string(scene3d_xml(scene))
    data = mujoco.MjData(model)
    for _ in range(int(round(scene.settle_s / model.opt.timestep))):
        mujoco.mj_step(model, data)
    if _took_bad_step(data) or not np.all(np.isfinite(data.qpos)):
        raise TissueSimulationError(
            "the sheet diverged while settling under gravity; lower Scene3DConfig.timestep "
            "or stiffness, or raise its mass"
        )
    data.time = 0.0
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    state.flags.writeable = False
    return state


def stereo_cameras(scene: Scene3DConfig) -> tuple[PinholeCamera, PinholeCamera]:
    """The (left, right) pinhole cameras of a 3-D scene, from its compiled model alone (the
    cameras are fixed in the world: no physics needs to run)."""
    model = mujoco.MjModel.from_xml_string(scene3d_xml(scene))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)  # the camera poses
    w, h = scene.image_width, scene.image_height
    return tuple(PinholeCamera.from_model(model, data, view, w, h) for view in STEREO_VIEWS)


class TissueSim3D:
    """A compiled 3-D tissue scene with a stereo camera and named accessors.

    The sheet starts settled on its support (``Scene3DConfig.settle_s`` under gravity), the
    grippers at their grasp points. Stepping raises :class:`TissueSimulationError` when the
    physics diverges; :attr:`diverged` then stays set until :meth:`reset` or :meth:`set_state`.

    Args:
        scene: scene parameters (sheet, support, grippers, markers, stereo camera).

    Examples:
        >>> sim = TissueSim3D(Scene3DConfig())
        >>> sim.tissue_mm().shape, sim.tissue_px("right").shape
        ((4, 3), (4, 2))
        >>> residual = sim.move_wrists(sim.wrist_mm() + [0.0, 0.0, -10.0], 0.5)  # lift 10 mm
    """

    def __init__(self, scene: Scene3DConfig) -> None:
        self.scene = scene
        self.physics = mjcf.Physics.from_xml_string(scene3d_xml(scene))
        self.model: mujoco.MjModel = self.physics.model.ptr
        self.data: mujoco.MjData = self.physics.data.ptr
        m = self.model
        arms = len(scene.grasp_uv)
        self._tissue_sites = np.array(
            [m.site(f"tissue_point{i}").id for i in range(len(scene.tissue_uv))]
        )
        self._wrist_sites = np.array([m.site(f"wrist{i}").id for i in range(arms)])
        self._mocap = np.array([m.body(f"gripper{i}").mocapid[0] for i in range(arms)])
        nx, ny = scene.nodes
        self._node_bodies = np.array(
            [m.body(node_name(c, r)).id for r in range(ny) for c in range(nx)]
        )
        self._fixed = np.array([scene.is_fixed(c, r) for r in range(ny) for c in range(nx)])
        mujoco.mj_kinematics(m, self.data)
        self.cameras: tuple[PinholeCamera, PinholeCamera] = tuple(
            PinholeCamera.from_model(m, self.data, view, scene.image_width, scene.image_height)
            for view in STEREO_VIEWS
        )
        self._R, self._t = self.cameras[0].world_to_camera()
        # The wrist marker's offset from its gripper's origin (the jaws), world metres.
        self._wrist_offset = self.wrist_xyz() - self.mocap_pos()
        # The jaws keep out of the support box grown by the jaw radius sideways and by the
        # node radius upwards: they may press the sheet flat onto the support, no lower.
        lo, hi = (np.array(c, dtype=np.float64) for c in scene.support_box)
        grow = np.array([scene.jaw_radius_m, scene.jaw_radius_m, scene.node_radius_m])
        self._keep_out = (lo - grow, hi + grow)
        self._rest_state = _settled_state(scene)
        self.set_state(self._rest_state)
        self._renderer: mujoco.Renderer | None = None
        self._options = {False: mujoco.MjvOption(), True: mujoco.MjvOption()}  # by ``fast``
        #: Set when a step met an unstable acceleration (MuJoCo silently reset the physics).
        self.diverged = False
        #: Per wrist: whether the last :meth:`move_wrists` lifted or moved its target out of
        #: the support (the residual it returned then says by how much).
        self.clipped = np.zeros(arms, dtype=bool)

    # -- state -----------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The full simulation state, gripper poses included (MuJoCo's ``mjSTATE_INTEGRATION``)."""
        state = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, state, _STATE)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_state`, recompute positions, clear :attr:`diverged`."""
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=np.float64), _STATE)
        mujoco.mj_forward(self.model, self.data)
        self.diverged = False

    def reset(self) -> None:
        """Return to the settled sheet with the grippers at their grasp points."""
        self.set_state(self._rest_state)

    # -- frames ----------------------------------------------------------------------------
    def to_camera_mm(self, world_xyz: np.ndarray) -> np.ndarray:
        """World points (metres, ``[..., 3]``) in the left camera's OpenCV frame, millimetres."""
        return 1e3 * (np.asarray(world_xyz, dtype=np.float64) @ self._R.T + self._t)

    def to_world(self, camera_mm: np.ndarray) -> np.ndarray:
        """Points in the left camera's OpenCV frame (millimetres, ``[..., 3]``) in the world,
        metres; the inverse of :meth:`to_camera_mm`."""
        return (1e-3 * np.asarray(camera_mm, dtype=np.float64) - self._t) @ self._R

    def camera(self, view: str) -> PinholeCamera:
        """The pinhole model of view ``"left"`` or ``"right"``."""
        if view not in STEREO_VIEWS:
            raise ValueError(f"unknown view {view!r}; use one of {STEREO_VIEWS}")
        return self.cameras[STEREO_VIEWS.index(view)]

    # -- named quantities ------------------------------------------------------------------
    def tissue_xyz(self) -> np.ndarray:
        """World positions of the tissue-point markers (sphere centres, on the sheet's top
        surface a node radius above their nodes), metres, ``[P, 3]``."""
        return self.data.site_xpos[self._tissue_sites].copy()

    def wrist_xyz(self) -> np.ndarray:
        """World positions of the wrist markers (sphere centres), metres, ``[A, 3]``."""
        return self.data.site_xpos[self._wrist_sites].copy()

    def tissue_mm(self) -> np.ndarray:
        """Tissue-point markers in the left camera's OpenCV frame, millimetres, ``[P, 3]``."""
        return self.to_camera_mm(self.tissue_xyz())

    def wrist_mm(self) -> np.ndarray:
        """Wrist markers in the left camera's OpenCV frame, millimetres, ``[A, 3]``."""
        return self.to_camera_mm(self.wrist_xyz())

    def tissue_px(self, view: str = "left") -> np.ndarray:
        """Exact projections of the tissue-point markers into ``view``, pixels, ``[P, 2]``."""
        return self.camera(view).project(self.tissue_xyz())

    def wrist_px(self, view: str = "left") -> np.ndarray:
        """Exact projections of the wrist markers into ``view``, pixels, ``[A, 2]``."""
        return self.camera(view).project(self.wrist_xyz())

    def node_xyz(self) -> np.ndarray:
        """World positions of every lattice node, row-major from the top-left, metres."""
        return self.data.xpos[self._node_bodies].copy()

    def fixed_mask(self) -> np.ndarray:
        """True for the attached nodes, in the order of :meth:`node_xyz`."""
        return self._fixed.copy()

    def mocap_pos(self) -> np.ndarray:
        """Current gripper (jaw) positions, world metres, ``[A, 3]``."""
        return self.data.mocap_pos[self._mocap].copy()

    @property
    def support_top_z(self) -> float:
        """Height of the support's top face in the world, metres."""
        return float(self.scene.support_box[1][2])

    # -- stepping --------------------------------------------------------------------------
    def substeps(self, period_s: float) -> int:
        """Physics steps in one control period."""
        return max(1, int(round(period_s / self.model.opt.timestep)))

    def keep_out_of_support(self, jaws: np.ndarray) -> np.ndarray:
        """Gripper (jaw) positions ``[..., 3]`` (world metres) moved out of the support.

        A position inside the support box grown by the jaw radius (sideways) and the node
        radius (upwards) goes to the nearest of that box's top and side faces; others are
        unchanged.
        """
        p = np.array(jaws, dtype=np.float64)
        lo, hi = self._keep_out
        # A nanometre of slack: a target on the face itself (the rest pose, after the round
        # trip through the camera frame) is not "inside" by a rounding error.
        inside = np.all((p > lo + _SLACK_M) & (p < hi - _SLACK_M), axis=-1)
        if not np.any(inside):
            return p
        q = p[inside]
        # Ways out: up through the top, or out through one of the four sides (not down).
        exits = np.stack(
            [hi[2] - q[:, 2], q[:, 0] - lo[0], hi[0] - q[:, 0], q[:, 1] - lo[1], hi[1] - q[:, 1]],
            axis=-1,
        )
        best = np.argmin(exits, axis=-1)
        rows = np.arange(len(q))
        axis = np.array([2, 0, 0, 1, 1])[best]
        bound = np.stack([hi[2], lo[0], hi[0], lo[1], hi[1]])[best]
        q[rows, axis] = bound
        p[inside] = q
        return p

    def gripper_path(self, target_jaws: np.ndarray, nsub: int) -> np.ndarray:
        """Mocap positions for every substep of a move, ``[nsub, nmocap, 3]``.

        A smoothstep profile (zero speed at both ends) along the straight line from where the
        grippers are, as in the planar sim; substeps whose line cuts a corner of the support
        are pushed out of it (:meth:`keep_out_of_support`).
        """
        start = self.data.mocap_pos.copy()
        end = start.copy()
        end[self._mocap] = target_jaws
        s = np.arange(1, nsub + 1) / nsub
        s = s * s * (3 - 2 * s)
        path = start[None] + s[:, None, None] * (end - start)[None]
        path[:, self._mocap] = self.keep_out_of_support(path[:, self._mocap])
        return path

    def move_wrists(self, desired_mm: np.ndarray, period_s: float) -> np.ndarray:
        """Move the wrist markers to camera-frame positions over one control period.

        The grippers move along straight lines (a smoothstep in time) while the physics steps;
        a target that would put the jaws into the support is lifted (or moved sideways) to
        its surface first, and :attr:`clipped` says which.

        Args:
            desired_mm: per wrist, the marker's position at the end of the period, in the left
                camera's OpenCV frame, millimetres, ``[A, 3]``.
            period_s: the control period, seconds.

        Returns:
            Per wrist, the distance between the desired and the reached marker position, mm,
            ``[A]``: 0 unless its target was clipped.

        Raises:
            TissueSimulationError: the physics diverged (unstable accelerations) or its state
                is no longer finite.
        """
        desired_mm = np.asarray(desired_mm, dtype=np.float64)
        arms = len(self._mocap)
        if desired_mm.shape != (arms, 3):
            raise ValueError(
                f"desired_mm must be [{arms}, 3] (one point per wrist), got {desired_mm.shape}"
            )
        jaws = self.to_world(desired_mm) - self._wrist_offset
        safe = self.keep_out_of_support(jaws)
        self.clipped = np.any(safe != jaws, axis=-1)
        self._step(self.gripper_path(safe, self.substeps(period_s)))
        return np.linalg.norm(self.wrist_mm() - desired_mm, axis=-1)

    def settle(self, periods: int, period_s: float = 0.5) -> None:
        """Hold the grippers where they are for ``periods`` control periods of ``period_s``
        seconds while the sheet settles.

        Raises:
            TissueSimulationError: as :meth:`move_wrists`.
        """
        nsub = self.substeps(period_s) * periods
        self._step(np.broadcast_to(self.data.mocap_pos, (nsub, *self.data.mocap_pos.shape)))

    def _step(self, path: np.ndarray) -> None:
        m, d = self.model, self.data
        for mocap in path:
            d.mocap_pos[:] = mocap
            mujoco.mj_step(m, d)
        # mj_step leaves the positions of the step's start: bring them up to the final state.
        mujoco.mj_kinematics(m, d)
        self.diverged |= _took_bad_step(d)
        if self.diverged or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            self.diverged = True
            raise TissueSimulationError(
                "the 3-D tissue's physics diverged (unstable accelerations); lower "
                "Scene3DConfig.timestep or stiffness, or command smaller wrist moves, then "
                "reset() the sim"
            )

    # -- rendering -------------------------------------------------------------------------
    def render(self, view: str = "left", *, fast: bool = False) -> np.ndarray:
        """Render one view offscreen: ``[H, W, 3]`` uint8 RGB.

        One ``mujoco.Renderer`` (one GL context) serves both views and is kept between calls.

        Args:
            view: ``"left"`` or ``"right"``.
            fast: hide the spring tendons, the sheet's look between its nodes. In software
                OpenGL (Mesa's llvmpipe, ``MUJOCO_GL=egl`` without a GPU) their ~340
                capsules take three quarters of a frame (measured 150 against 37 ms a view
                on this 2-core machine, loaded); the node spheres, markers and grippers stay,
                and the markers' centroids stay on their projections.
        """
        self.camera(view)  # validates the name
        if self._renderer is None:
            self._renderer = mujoco.Renderer(
                self.model, self.scene.image_height, self.scene.image_width
            )
            for look in (False, True):
                self._options[look].flags[mujoco.mjtVisFlag.mjVIS_TENDON] = not look
        self._renderer.update_scene(self.data, camera=view, scene_option=self._options[fast])
        return self._renderer.render()

    def render_pair(self, *, fast: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Render both views: ``(left, right)``, each ``[H, W, 3]`` uint8 RGB (``fast``: as
        :meth:`render`)."""
        return self.render("left", fast=fast), self.render("right", fast=fast)

    def close(self) -> None:
        """Free the offscreen renderer, if one was made."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
