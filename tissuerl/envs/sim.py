"""One simulated tissue: compiled physics, named quantities, and control-period stepping.

This is the "physics" layer of the scene/task/env split (dm_control's ``suite/cartpole.py``):
it knows where the markers and grippers are and how to move the grippers, but nothing about
targets, rewards or episodes (``task.py``) or TorchRL (``tissue_env.py``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from dm_control import mjcf

from tissuerl.envs.camera import PinholeCamera
from tissuerl.envs.scene import SceneConfig, build_scene, lattice_triangles, node_name, shaft_axis
from tissuerl.planners.occlusion import InstrumentView

__all__ = ["TissueSim", "TissueSimulationError", "scene_xml", "step_period"]

# INTEGRATION is everything that affects the future (physics plus mocap poses); rollout's
# initial state must be FULLPHYSICS, which leaves the mocap poses out.
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_MOCAP = mujoco.mjtState.mjSTATE_MOCAP_POS


def _tier_factor(tendon_name: str, scene: SceneConfig) -> float:
    """A lattice spring's share of the lattice stiffness: 1, its stiffening tier's factor for
    a tier spring (named ``s..._t<k>`` by the scene builder), or the bending factor for a
    two-cell spring (``b...``)."""
    if tendon_name.startswith("b"):
        return scene.bend_stiffness_factor
    _, sep, tier = tendon_name.rpartition("_t")
    return scene.stiffening[int(tier)][1] if sep and tier.isdigit() else 1.0


_BADQACC = mujoco.mjtWarning.mjWARN_BADQACC


def _took_bad_step(data: mujoco.MjData) -> bool:
    """Whether MuJoCo met a NaN/huge acceleration since the last call (and reset the state:
    ``mj_step`` then restarts from the model's rest pose, so positions stay finite)."""
    count = data.warning[_BADQACC].number
    data.warning[_BADQACC].number = 0
    return count > 0


class TissueSimulationError(RuntimeError):
    """The tissue simulation became invalid (an element folded over, or the physics diverged)."""


@functools.lru_cache(maxsize=32)
def scene_xml(scene: SceneConfig) -> str:
    """The MJCF text of a scene, cached: generating it through dm_control takes seconds, while
    compiling it takes milliseconds, and batched or randomised envs compile it many times."""
    return build_scene(scene).to_xml_string()


class TissueSim:
    """A compiled tissue scene with named accessors.

    Args:
        scene: scene parameters (size, mass, stiffness, damping, grasp and tissue points).

    Examples:
        >>> sim = TissueSim(SceneConfig())
        >>> sim.tissue_px().shape
        (4, 2)
    """

    def __init__(self, scene: SceneConfig) -> None:
        self.scene = scene
        self.physics = mjcf.Physics.from_xml_string(scene_xml(scene))
        self.model: mujoco.MjModel = self.physics.model.ptr
        self.data: mujoco.MjData = self.physics.data.ptr
        m = self.model
        self._tissue_sites = np.array(
            [m.site(f"tissue_point{i}").id for i in range(len(scene.tissue_uv))]
        )
        self._wrist_sites = np.array([m.site(f"wrist{i}").id for i in range(len(scene.grasp_uv))])
        self._mocap = np.array(
            [m.body(f"gripper{i}").mocapid[0] for i in range(len(scene.grasp_uv))]
        )
        nx, ny = scene.nodes
        self._node_bodies = np.array(
            [m.body(node_name(c, r)).id for r in range(ny) for c in range(nx)]
        )
        self._triangles = lattice_triangles(scene.nodes)
        self._grip_tendons = np.array(
            [m.tendon(i).name.startswith("grip") for i in range(m.ntendon)]
        )
        # Lattice springs and their strain-stiffening tiers, with each one's share of the
        # lattice stiffness (1 for a lattice spring, the tier's factor for a tier spring).
        self._springs = np.flatnonzero(~self._grip_tendons)
        self._spring_factor = np.array(
            [_tier_factor(m.tendon(i).name, scene) for i in self._springs]
        )
        self._spring_scale = np.ones(len(self._springs))
        self._stiffness = scene.stiffness
        self._boundary = np.array([scene.is_fixed(c, r) for r in range(ny) for c in range(nx)])
        mujoco.mj_forward(m, self.data)
        ends = [m.wrap_objid[m.tendon_adr[i] + np.arange(2)] for i in self._springs]
        self._spring_mid_xy = np.array([self.data.site_xpos[e, :2].mean(axis=0) for e in ends])
        self.camera = PinholeCamera.from_model(
            m, self.data, "top", scene.image_width, scene.image_height
        )
        # Height of each wrist marker above its gripper's origin, read from the compiled model.
        self._wrist_height = self.wrist_xyz()[:, 2] - self.mocap_pos()[:, 2]
        self._rest_state = self.get_state()
        self._rest_area = self._signed_areas()
        self._renderers: dict[bool, tuple[mujoco.Renderer, mujoco.MjvOption]] = {}
        #: Set when a step met an unstable acceleration (MuJoCo silently reset the physics).
        self.diverged = False

    # -- state -----------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The full simulation state, gripper poses included (MuJoCo's ``mjSTATE_INTEGRATION``)."""
        return self._get(_STATE)

    def _get(self, spec: mujoco.mjtState) -> np.ndarray:
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_state` and recompute positions."""
        mujoco.mj_setState(self.model, self.data, state, _STATE)
        mujoco.mj_kinematics(self.model, self.data)

    def reset(self) -> None:
        """Return to the tissue at rest with the grippers at the grasp points."""
        self.set_state(self._rest_state)

    def set_params(self, stiffness: float | None = None, damping: float | None = None) -> None:
        """Change the lattice spring stiffness (N/m) or the node damping (N s/m) in place.

        The strain-stiffening tier springs follow the lattice stiffness (each keeps its factor),
        as does a local scale from :meth:`set_stiffness_scale`; the grip springs are untouched.
        """
        if stiffness is not None:
            self._stiffness = stiffness
            self._write_stiffness()
        if damping is not None:
            self.model.dof_damping[:] = damping

    def set_stiffness_scale(self, scale: np.ndarray | None) -> None:
        """Scale each lattice spring's stiffness locally (e.g. a stiff inclusion), in place.

        Args:
            scale: per spring of :meth:`spring_midpoints_xy` (tiers included), a dimensionless
                factor on top of the lattice stiffness; None restores 1 everywhere.
        """
        n = len(self._springs)
        self._spring_scale = np.ones(n) if scale is None else np.broadcast_to(scale, (n,)).copy()
        self._write_stiffness()

    def _write_stiffness(self) -> None:
        stiffness = self._stiffness * self._spring_factor * self._spring_scale
        self.model.tendon_stiffness[self._springs] = stiffness

    @property
    def spring_tendons(self) -> np.ndarray:
        """Model tendon ids of the lattice springs and their tiers (not the grip springs)."""
        return self._springs.copy()

    def spring_midpoints_xy(self) -> np.ndarray:
        """World (x, y) of each lattice spring's midpoint at rest, metres, ``[S, 2]``, in the
        order of :attr:`spring_tendons`."""
        return self._spring_mid_xy.copy()

    # -- named quantities ------------------------------------------------------------------
    def tissue_xyz(self) -> np.ndarray:
        """World positions of the tissue-point markers, metres, ``[P, 3]``."""
        return self.data.site_xpos[self._tissue_sites].copy()

    def wrist_xyz(self) -> np.ndarray:
        """World positions of the wrist markers, metres, ``[A, 3]``."""
        return self.data.site_xpos[self._wrist_sites].copy()

    def tissue_px(self) -> np.ndarray:
        """Exact projections of the tissue-point markers, pixels, ``[P, 2]``."""
        return self.camera.project(self.tissue_xyz())

    def wrist_px(self) -> np.ndarray:
        """Exact projections of the wrist markers, pixels, ``[A, 2]``."""
        return self.camera.project(self.wrist_xyz())

    def node_xy(self) -> np.ndarray:
        """World (x, y) of every lattice node, row-major from the top-left, metres."""
        return self.data.xpos[self._node_bodies, :2].copy()

    def boundary_mask(self) -> np.ndarray:
        """True for the fixed boundary nodes, in the order of :meth:`node_xy`."""
        return self._boundary.copy()

    def _signed_areas(self) -> np.ndarray:
        xy = self.node_xy()
        a, b, c = (xy[self._triangles[:, k]] for k in range(3))
        return 0.5 * (
            (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        )

    def min_area_ratio(self) -> float:
        """Smallest signed triangle area relative to its rest area; below 0 means folded."""
        return float(np.min(self._signed_areas() / self._rest_area))

    def instrument_view(self) -> InstrumentView:
        """How the instruments look in the camera, in pixels: each shaft's vanishing point
        and half-width at its wrist (zero where the scene draws no shafts), the wrist discs'
        and the markers' radii (:class:`~tissuerl.planners.OcclusionCost` predicts from it
        which markers they hide)."""
        cfg, cam = self.scene, self.camera
        f, arms = cam.focal_px, len(cfg.grasp_uv)
        vanish, half = np.zeros((arms, 2)), np.zeros(arms)
        if cfg.instrument_shafts:
            for a in range(arms):
                start, direction = shaft_axis(cfg, a)
                vanish[a] = cam.vanishing_point(-direction)  # the shaft rises towards the camera
                half[a] = f * cfg.shaft_radius_m / cam.depth(self.mocap_pos()[a] + start)
        return InstrumentView(
            vanishing_px=vanish,
            shaft_half_width_px=half,
            wrist_radius_px=float(f * cfg.wrist_radius_m / cam.depth(self.wrist_xyz()).mean()),
            marker_radius_px=float(f * cfg.marker_radius_m / cam.depth(self.tissue_xyz()).mean()),
        )

    def wrist_mocap_for_px(self, wrist_px: np.ndarray) -> np.ndarray:
        """Mocap positions that put each wrist marker exactly on the given pixels, ``[A, 3]``."""
        world = np.stack(
            [
                self.camera.unproject_to_plane(px, float(h))
                for px, h in zip(
                    np.asarray(wrist_px, dtype=np.float64), self._wrist_height, strict=True
                )
            ]
        )
        world[:, 2] -= self._wrist_height
        return world

    def mocap_pos(self) -> np.ndarray:
        """Current gripper (mocap) positions, metres, ``[A, 3]``."""
        return self.data.mocap_pos[self._mocap].copy()

    # -- rendering -------------------------------------------------------------------------
    def render(self, *, fast: bool = False) -> np.ndarray:
        """Render the top-down camera offscreen: ``[H, W, 3]`` uint8 RGB.

        Args:
            fast: a cheaper look with the same markers, for recordings of hundreds of frames.
                Software OpenGL (Mesa's llvmpipe, what ``MUJOCO_GL=egl`` gives without a GPU)
                spends most of a frame on the lattice's ~570 spring tendons and much of the
                rest on the finely tessellated node spheres; the fast look hides the springs
                and tessellates curved geoms with 16 x 8 facets (in its own GL context only).
                The node spheres, the green tissue markers, the grippers and the blue wrist
                markers stay where they are: tracked centroids stay within ~0.06 px of the
                exact projection, as on the full render.
        """
        if fast not in self._renderers:
            quality = self.model.vis.quality
            saved = quality.numslices, quality.numstacks
            if fast:
                # Built-in geom meshes are tessellated when the GL context is made; the
                # model's settings are restored after, so the full look is unaffected.
                quality.numslices, quality.numstacks = 16, 8
            try:
                renderer = mujoco.Renderer(
                    self.model, self.scene.image_height, self.scene.image_width
                )
            finally:
                quality.numslices, quality.numstacks = saved
            option = mujoco.MjvOption()
            option.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = not fast
            self._renderers[fast] = (renderer, option)
        renderer, option = self._renderers[fast]
        renderer.update_scene(self.data, camera="top", scene_option=option)
        return renderer.render()

    def close(self) -> None:
        """Free the offscreen renderers, if any were made."""
        for renderer, _ in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # -- stepping --------------------------------------------------------------------------
    def substeps(self, period_s: float) -> int:
        """Physics steps in one control period."""
        return max(1, int(round(period_s / self.model.opt.timestep)))

    def gripper_path(self, target_mocap: np.ndarray, nsub: int) -> np.ndarray:
        """Mocap positions for every substep of a move, ``[nsub, nmocap * 3]``.

        The grippers follow a smoothstep profile (zero speed at both ends), as a servoed wrist
        would, rather than jumping, which would jerk the tissue.
        """
        start = self.data.mocap_pos.copy()
        end = start.copy()
        end[self._mocap] = target_mocap
        s = np.arange(1, nsub + 1) / nsub
        s = s * s * (3 - 2 * s)
        path = start[None] + s[:, None, None] * (end - start)[None]
        return path.reshape(nsub, -1)


def step_period(
    sims: Sequence[TissueSim],
    targets_mocap: Sequence[np.ndarray],
    nsub: int,
    rollout: mujoco.rollout.Rollout | None = None,
    thread_data: Sequence[mujoco.MjData] | None = None,
    on_substep: Callable[[int], None] | None = None,
    substep_every: int = 1,
) -> None:
    """Advance several tissues by one control period while their grippers move to targets.

    With one tissue and no thread pool, steps MuJoCo directly; otherwise uses
    ``mujoco.rollout`` so the tissues are integrated in parallel on native threads.

    Args:
        sims: the tissues to step (modified in place).
        targets_mocap: per tissue, the gripper positions at the end of the period, ``[A, 3]``.
        nsub: physics steps in the period.
        rollout: a ``mujoco.rollout.Rollout`` thread pool, or None to step serially.
        thread_data: one scratch ``MjData`` per pool thread (required with ``rollout``).
        on_substep: called with the substep index ``k`` (0-based) after every
            ``substep_every``-th physics step, with positions up to date, e.g. to render
            frames inside a period; serial stepping only (not with ``rollout``).
        substep_every: how often ``on_substep`` is called, in physics steps.
    """
    if on_substep is not None and rollout is not None:
        raise ValueError("on_substep needs serial stepping (rollout=None)")
    paths = [sim.gripper_path(t, nsub) for sim, t in zip(sims, targets_mocap, strict=True)]
    if rollout is None:
        for sim, path in zip(sims, paths, strict=True):
            m, d = sim.model, sim.data
            for k in range(nsub):
                d.mocap_pos[:] = path[k].reshape(-1, 3)
                mujoco.mj_step(m, d)
                if on_substep is not None and (k + 1) % substep_every == 0:
                    mujoco.mj_kinematics(m, d)
                    on_substep(k)
            mujoco.mj_kinematics(m, d)
            sim.diverged |= _took_bad_step(d)
        return
    initial = np.stack([sim._get(_FULL) for sim in sims])
    control = np.stack(paths)
    state, _ = rollout.rollout(
        [sim.model for sim in sims],
        list(thread_data),
        initial,
        control,
        control_spec=_MOCAP.value,
    )
    if any([_took_bad_step(d) for d in thread_data]):  # a thread cannot say which tissue
        for sim in sims:
            sim.diverged = True
    for sim, final, path in zip(sims, state[:, -1], paths, strict=True):
        mujoco.mj_setState(sim.model, sim.data, final, _FULL)
        sim.data.mocap_pos[:] = path[-1].reshape(-1, 3)
        mujoco.mj_kinematics(sim.model, sim.data)
