"""The tissue-positioning task: configuration, workspace, episode start and reachable targets.

The "task" layer of the scene/task/env split: episode logic over a :class:`TissueSim`, with the
random state passed in explicitly (dm_control's ``initialize_episode(physics, random_state)``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tissuerl.costs import SUCCESS_PX2
from tissuerl.envs.scene import SceneConfig
from tissuerl.envs.sim import TissueSim, TissueSimulationError, step_period
from tissuerl.envs.spec import TaskSpec, bound_and_clip

__all__ = ["TissueConfig", "TissueTask", "WristCommand"]


@dataclasses.dataclass(frozen=True)
class TissueConfig:
    """Everything that defines the simulated task; one source of truth for its defaults.

    Args:
        scene: the physical scene (lattice, grasp points, markers, camera).
        control_period: seconds of simulated time per env step (the paper's 0.5 s).
        max_step_px: bound on each wrist's commanded displacement per step, pixels.
        workspace_half_px: half side of each wrist's square workspace, pixels, centred on the
            wrist's rest position (the paper restricts the wrists to avoid occluding markers).
        success_px2: the episode terminates below this total error, px² (the paper's 50).
        max_steps: the episode is truncated after this many steps (the paper's 1,000).
        target_settle_periods: control periods the scratch physics settles before a sampled
            target is recorded.
        stiffness_range: per-episode uniform range for the lattice stiffness, N/m, or None.
        damping_range: per-episode uniform range for node damping, N s/m, or None.
        grasp_jitter_nodes: per-episode random shift of each grasp point by up to this many
            lattice nodes along each axis (0: fixed grasp points).
        init_wrist_px: per-episode uniform random start offset of each wrist, pixels (0: the
            tissue starts at rest with the wrists at their grasp points).
        min_area_ratio: an element whose signed area falls below this fraction of its rest area
            counts as inverted and ends the episode with :class:`TissueSimulationError`.
        target_draw: ``"settled"``: sampled targets are where the tissue settles for one
            random wrist placement (reachable); ``"per_point"``: each point's target comes
            from a placement of its own (the paper's, not always reachable), and each
            episode is judged against its target's floor (``tissuerl.envs.floor``):
            success below floor + ``success_px2``.
        inclusion_radius_frac: radius of a stiff inclusion (e.g. a tumour), as a fraction of
            the sheet width; per episode its centre is drawn uniformly over the interior and
            every lattice spring whose rest midpoint lies within the radius is stiffened
            (0: no inclusion).
        inclusion_stiffness_factor: stiffness of the inclusion's springs relative to the
            surrounding tissue, dimensionless. The springs are integrated explicitly: at the
            default 5 ms step, 5 ran stably (5 seeds x 40 random steps) while 6 and above
            diverged; 10 needs ``SceneConfig.timestep=0.0025`` (twice the cost per period).
    """

    scene: SceneConfig = SceneConfig()
    control_period: float = 0.5
    max_step_px: float = 10.0
    workspace_half_px: float = 45.0
    success_px2: float = SUCCESS_PX2
    max_steps: int = 1000
    target_settle_periods: int = 3
    stiffness_range: tuple[float, float] | None = None
    damping_range: tuple[float, float] | None = None
    grasp_jitter_nodes: int = 0
    init_wrist_px: float = 0.0
    min_area_ratio: float = 0.0
    target_draw: str = "settled"
    # Tumours are several times stiffer than the tissue around them: elastography measures
    # ratios of about 3-10 (e.g. infiltrating ductal carcinoma against glandular breast tissue,
    # Krouskop et al., Ultrasonic Imaging 20, 1998, at 5-20 % precompression; liver tumours
    # against the parenchyma in shear-wave elastography, a few times). A 1 cm lesion in this
    # 16 cm sheet is a radius fraction of about 0.03, under one lattice cell; 0.1 (radius
    # 1.6 cm) stiffens the springs of a few cells.
    inclusion_radius_frac: float = 0.0
    inclusion_stiffness_factor: float = 1.0

    def __post_init__(self) -> None:
        TaskSpec.of(self)  # the contract's own checks: counts, bound, period, thresholds
        if not self.workspace_half_px > 0:
            raise ValueError(
                f"TissueConfig.workspace_half_px must be positive, got {self.workspace_half_px}"
            )
        if self.target_draw not in ("settled", "per_point"):
            raise ValueError(
                "TissueConfig.target_draw must be 'settled' or 'per_point', "
                f"got {self.target_draw!r}"
            )
        if self.init_wrist_px > self.workspace_half_px:
            raise ValueError("TissueConfig.init_wrist_px must not exceed workspace_half_px")
        for name in ("stiffness_range", "damping_range"):
            rng = getattr(self, name)
            if rng is not None and not (0 <= rng[0] <= rng[1]):
                raise ValueError(f"TissueConfig.{name} must be (low, high) with 0 <= low <= high")
        if not (self.inclusion_radius_frac >= 0 and self.inclusion_stiffness_factor > 0):
            raise ValueError(
                "TissueConfig needs inclusion_radius_frac >= 0 and inclusion_stiffness_factor > 0"
            )

    @property
    def num_points(self) -> int:
        """Number of tissue points (markers)."""
        return len(self.scene.tissue_uv)

    @property
    def num_arms(self) -> int:
        """Number of arms (grippers, wrists)."""
        return len(self.scene.grasp_uv)

    @property
    def image_width(self) -> int:
        """Camera image width, pixels."""
        return self.scene.image_width

    @property
    def image_height(self) -> int:
        """Camera image height, pixels."""
        return self.scene.image_height


@dataclasses.dataclass(frozen=True)
class WristCommand:
    """One control period's command, after the action bound and the workspace.

    Args:
        wrist_px: desired wrist pixels at the end of the period, ``[A, 2]``.
        clipped: per arm, whether the bound or the workspace changed the action, ``[A]``.
        mocap: gripper (mocap) positions that put the wrists on ``wrist_px``, metres, ``[A, 3]``.
    """

    wrist_px: np.ndarray
    clipped: np.ndarray
    mocap: np.ndarray


class TissueTask:
    """Episode logic over one simulated tissue.

    Args:
        config: the task configuration.
    """

    def __init__(self, config: TissueConfig) -> None:
        self.config = config
        self.sim = TissueSim(config.scene)
        self._scene = config.scene
        self.rest_wrist_px = self.sim.wrist_px()
        self.rest_tissue_px = self.sim.tissue_px()
        self.nsub = self.sim.substeps(config.control_period)
        # Centre of this episode's stiff inclusion as sheet fractions (u, v), None without one.
        self.inclusion_uv: tuple[float, float] | None = None

    @property
    def workspace_px(self) -> np.ndarray:
        """Per-arm workspace ``[A, 2, 2]``: ``[[u_min, v_min], [u_max, v_max]]`` in pixels."""
        h = self.config.workspace_half_px
        return np.stack([self.rest_wrist_px - h, self.rest_wrist_px + h], axis=1)

    def clip_to_workspace(self, wrist_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip desired wrist pixels into the workspace; returns (clipped pixels, was clipped)."""
        ws = self.workspace_px
        clipped = np.clip(wrist_px, ws[:, 0], ws[:, 1])
        return clipped, np.any(np.abs(clipped - wrist_px) > 1e-9, axis=-1)

    def command(self, action: np.ndarray) -> WristCommand:
        """Turn an action (wrist displacements, pixels, ``[A, 2]``) into this period's command.

        The action is bounded to ``max_step_px`` and the desired positions clipped into the
        workspace (:func:`~tissuerl.envs.spec.bound_and_clip`, the contract's own rule);
        both are reported per arm in ``clipped``, never silently applied.
        """
        want, clipped = bound_and_clip(
            self.sim.wrist_px(), action, self.config.max_step_px, self.workspace_px
        )
        return WristCommand(want, clipped, self.sim.wrist_mocap_for_px(want))

    def check_valid(self, where: str) -> None:
        """Raise :class:`TissueSimulationError` if the physics diverged or an element folded.

        Args:
            where: what to name in the message (e.g. ``"tissue 0 at step 12"``).
        """
        if self.sim.diverged or not np.all(np.isfinite(self.sim.data.qpos)):
            self.sim.diverged = False
            raise TissueSimulationError(
                f"{where}: the physics diverged (unstable accelerations); lower "
                "SceneConfig.timestep or the spring stiffnesses"
            )
        ratio = self.sim.min_area_ratio()
        if ratio <= self.config.min_area_ratio:
            raise TissueSimulationError(
                f"{where}: an element folded over (signed area ratio {ratio:.3f}); lower "
                "SceneConfig.grip_stiffness or the workspace size"
            )

    def initialize_episode(self, random_state: np.random.Generator) -> None:
        """Apply per-episode randomisation and put the tissue in its starting state."""
        cfg = self.config
        if cfg.grasp_jitter_nodes > 0:
            self._rebuild_with_jittered_grasp(random_state)
        stiffness = damping = None
        if cfg.stiffness_range is not None:
            stiffness = random_state.uniform(*cfg.stiffness_range)
        if cfg.damping_range is not None:
            damping = random_state.uniform(*cfg.damping_range)
        self.sim.set_params(stiffness=stiffness, damping=damping)
        # Drawn after the stiffness and damping, and only with an inclusion, so that a
        # configuration without one consumes exactly the random numbers it always did.
        if cfg.inclusion_radius_frac > 0:
            self._place_inclusion(random_state)
        self.sim.reset()
        if cfg.init_wrist_px > 0:
            offset = random_state.uniform(
                -cfg.init_wrist_px, cfg.init_wrist_px, size=self.rest_wrist_px.shape
            )
            self.settle_at(self.rest_wrist_px + offset)

    def _place_inclusion(self, random_state: np.random.Generator) -> None:
        """Stiffen the springs within the inclusion around a random centre (in place)."""
        cfg, scene = self.config, self._scene
        nx, ny = scene.nodes
        # Uniform over the interior: the span of the free (non-boundary) nodes.
        u = random_state.uniform(1 / (nx - 1), 1 - 1 / (nx - 1))
        v = random_state.uniform(1 / (ny - 1), 1 - 1 / (ny - 1))
        centre = np.asarray(scene.uv_to_xy((u, v)))
        radius = cfg.inclusion_radius_frac * scene.size_m[0]
        inside = np.linalg.norm(self.sim.spring_midpoints_xy() - centre, axis=1) <= radius
        self.sim.set_stiffness_scale(np.where(inside, cfg.inclusion_stiffness_factor, 1.0))
        self.inclusion_uv = (float(u), float(v))

    def _rebuild_with_jittered_grasp(self, random_state: np.random.Generator) -> None:
        base = self.config.scene
        nx, ny = base.nodes
        j = self.config.grasp_jitter_nodes
        shifted = []
        for u, v in base.grasp_uv:
            du, dv = random_state.integers(-j, j + 1, size=2)
            shifted.append((u + du / (nx - 1), v + dv / (ny - 1)))
        scene = dataclasses.replace(base, grasp_uv=tuple(shifted))
        if scene != self._scene:
            self.sim.close()
            self.sim = TissueSim(scene)
            self._scene = scene
            self.rest_wrist_px = self.sim.wrist_px()
            self.rest_tissue_px = self.sim.tissue_px()

    def settle_at(self, wrist_px: np.ndarray, sim: TissueSim | None = None) -> None:
        """Drive the wrists to pixels over one period, then hold them while the tissue settles."""
        sim = self.sim if sim is None else sim
        target = sim.wrist_mocap_for_px(self.clip_to_workspace(wrist_px)[0])
        for _ in range(1 + self.config.target_settle_periods):
            step_period([sim], [target], self.nsub)

    def settled_tissue(self, wrist_px: np.ndarray) -> np.ndarray:
        """Where the tissue points settle with the wrists held at ``wrist_px`` (``[A, 2]``).

        Settles from the rest state; the episode's own state is saved first and restored
        after, so it is untouched.

        Returns:
            Tissue-point pixels, ``[P, 2]``.
        """
        saved = self.sim.get_state()
        try:
            self.sim.reset()
            self.settle_at(wrist_px)
            self.check_valid("settling a target")
            return self.sim.tissue_px()
        finally:
            self.sim.set_state(saved)

    def sample_target(self, random_state: np.random.Generator) -> np.ndarray:
        """A reachable target: where the tissue points settle for a random wrist placement.

        The same draw as :meth:`tissuerl.envs.TaskEnv.sample_target`: the wrists uniformly
        random in their workspaces, then :meth:`settled_tissue`.

        Returns:
            Target tissue-point pixels, ``[P, 2]``.
        """
        ws = self.workspace_px
        return self.settled_tissue(random_state.uniform(ws[:, 0], ws[:, 1]))
