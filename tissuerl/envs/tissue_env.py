"""The simulated tissue: the MuJoCo backend of the task contract (:mod:`tissuerl.envs.contract`)."""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np
import torch

from tissuerl.envs.contract import TaskEnv
from tissuerl.envs.floor import target_floor
from tissuerl.envs.sim import step_period
from tissuerl.envs.task import TissueConfig, TissueTask

if TYPE_CHECKING:
    from tissuerl.planners import InstrumentView
    from tissuerl.vision import TrackerConfig

__all__ = ["TissueEnv"]

#: Floors found so far, by scene, tissue parameters and target: the search costs about 1 s,
#: and studies judge several methods on the same targets.
_FLOORS: dict[tuple, float] = {}


class TissueEnv(TaskEnv):
    """Move four marked points of a soft tissue sheet onto targets in the camera image.

    ## Description
    A planar sheet of tissue (a MuJoCo lattice of point masses and springs, boundary fixed) is
    held by two grippers, each attracted to a small patch of the sheet by springs. A fixed
    top-down camera sees four green tissue markers and the two grippers' blue wrist markers.
    The agent moves the wrists in the image; the tissue follows through its own dynamics.
    This is the simulated counterpart of the paper's CHAI3D scene.

    ## Action Space
    ``action`` ``[*B, A, 2]`` float32 pixels, ``Bounded`` to ``+-max_step_px``: the desired
    image-space displacement of each wrist over one control period. The wrist is servoed
    exactly onto its new desired pixel (the physics moves the gripper along a smooth path over
    the period). A desired position outside the arm's workspace square is clipped onto it, and
    the step reports ``clipped`` for that arm.

    ## Observation Space
    - ``tissue_px`` ``[*B, P, 2]``: tissue-point positions, pixels (exact projection).
    - ``robot_px`` ``[*B, A, 2]``: wrist positions, pixels.
    - ``target_px`` ``[*B, P, 2]``: desired tissue-point positions, pixels.
    - ``error_px2`` ``[*B, 1]``: total error, px².
    - ``clipped`` ``[*B, A]`` bool: the last move was clipped by the workspace or the bound.
    - ``servo_residual_px`` ``[*B, A]``: distance of each wrist from its desired pixel after
      the servo, pixels.
    - ``pixels`` ``[*B, H, W, 3]`` uint8 RGB, with ``from_pixels=True``.
    - With ``obs_source="vision"``, ``tissue_px`` and ``robot_px`` are what
      :class:`~tissuerl.vision.VisionTransform` tracks in the rendered frames (colour
      segmentation and Kalman filtering), and ``tissue_found`` ``[*B, P]``, ``robot_found``
      ``[*B, A]`` and ``tracking_ok`` ``[*B, 1]`` (bool) are added. ``error_px2``, the reward
      and termination stay the simulator's ground truth.

    ## Reward
    ``-total_error(tissue_px, target_px)`` in px²: minus the sum over tissue points of the
    squared pixel distance to the target (``tissuerl.costs.total_error``).

    ## Starting State
    The tissue at rest and the wrists at the grasp points (or a random settled offset with
    ``init_wrist_px``), with optional per-episode stiffness, damping and grasp randomisation.
    Targets are the reset input's ``target_px`` if given, else sampled reachable targets: the
    tissue points' settled positions for a uniformly random wrist placement in the workspace
    (with ``target_draw="per_point"``, each point's from a placement of its own: not always
    reachable together).

    ## Episode End
    ``terminated`` when the total error falls below ``success_px2`` (50 px²), plus the
    target's floor with ``target_draw="per_point"`` (the best error any wrist placement
    reaches, ``tissuerl.envs.floor``; see ``episode_success_px2``); ``truncated``
    after ``max_steps`` (1,000). An inverted element or diverged physics raises
    :class:`~tissuerl.envs.sim.TissueSimulationError`.

    ## Arguments
    Args:
        config: task configuration (``TissueConfig()`` by default).
        from_pixels: also render the camera into ``pixels``.
        obs_source: ``"state"``: marker positions are the exact projection; ``"vision"``: they
            are tracked in the rendered frames (implies ``from_pixels=True``).
        tracker_config: tracker settings for ``obs_source="vision"`` (default: green tissue
            points and blue wrists, counts from the task).
        batch_size: ``()`` for one tissue or ``[B]`` for B tissues stepped together on native
            threads (``mujoco.rollout``).
        num_threads: threads for batched stepping (default: 2, this machine's cores).
        seed: seed of the environment's random generator.
        device: torch device of the outputs.

    Examples:
        >>> env = TissueEnv(seed=0)
        >>> td = env.reset()
        >>> td["tissue_px"].shape
        torch.Size([4, 2])
        >>> td = env.rollout(3)
        >>> td["next", "reward"].shape
        torch.Size([3, 1])
    """

    renders = True

    def __init__(
        self,
        config: TissueConfig | None = None,
        *,
        from_pixels: bool = False,
        obs_source: str = "state",
        tracker_config: TrackerConfig | None = None,
        batch_size: tuple[int, ...] | torch.Size = (),
        num_threads: int = 2,
        seed: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = config if config is not None else TissueConfig()
        super().__init__(
            self.config,
            from_pixels=from_pixels,
            obs_source=obs_source,
            tracker_config=tracker_config,
            batch_size=batch_size,
            seed=seed,
            device=device,
        )
        n = self.batch_size.numel()
        self.target_draw = self.config.target_draw
        self.tasks = [TissueTask(self.config) for _ in range(n)]
        self._targets[:] = np.stack([t.rest_tissue_px for t in self.tasks])
        self._pool = None
        self._thread_data = None
        if n > 1 and num_threads > 1:
            self._pool = mujoco.rollout.Rollout(nthread=num_threads)
            self._thread_data = [mujoco.MjData(self.tasks[0].sim.model) for _ in range(num_threads)]
        self._make_specs()

    @property
    def marker_area_scale(self) -> float:
        """Area ratio of a marker disc in this camera to the paper's (zoom and height)."""
        return self.config.scene.marker_area_scale

    def project(self, points_xyz: np.ndarray) -> np.ndarray:
        """Exact pinhole projection of world points (metres, ``[..., 3]``) to pixels."""
        return self.tasks[0].sim.camera.project(points_xyz)

    def instrument_view(self) -> InstrumentView:
        """How the instruments look in the camera, pixels (:meth:`TissueSim.instrument_view`):
        what :class:`~tissuerl.planners.OcclusionCost` needs to predict hidden markers."""
        return self.tasks[0].sim.instrument_view()

    def true_tissue_px(self) -> np.ndarray:
        """The exact projection of the tissue points now, pixels ``[*B, P, 2]``: the ground
        truth beside what vision tracks (``tissue_px`` with ``obs_source="vision"``)."""
        out = np.stack([t.sim.tissue_px() for t in self.tasks])
        return out.reshape(*self.batch_size, *out.shape[1:])

    def render(self, index: int = 0) -> np.ndarray:
        """Render tissue ``index``'s camera: ``[H, W, 3]`` uint8 RGB."""
        return self.tasks[index].sim.render()

    # -- the backend: MuJoCo tissues ---------------------------------------------------------
    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        self.tasks[index].initialize_episode(rng)

    def _workspaces(self) -> np.ndarray:
        return np.stack([t.workspace_px for t in self.tasks])

    def _wrist_px(self) -> np.ndarray:
        return np.stack([t.sim.wrist_px() for t in self.tasks])

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        return self.tasks[index].settled_tissue(wrist_px)

    def _target_floor(self, target_px: np.ndarray, index: int) -> float:
        if self.target_draw != "per_point":
            return 0.0  # reachable by construction
        task = self.tasks[index]
        key = (
            task.sim.scene,
            self.config,
            task.sim.model.tendon_stiffness.tobytes(),
            task.sim.model.dof_damping.tobytes(),
            np.asarray(target_px, dtype=np.float32).tobytes(),
        )
        if key not in _FLOORS:
            # the squares' centres and four placements seeded by the target: the search is
            # local, and a start far from the best placement may end in another minimum
            rng = np.random.default_rng(zlib.crc32(key[-1]))
            ws = task.workspace_px  # [A, 2, 2]
            random = rng.uniform(ws[:, 0], ws[:, 1], (4, *ws[:, 0].shape))
            starts = np.concatenate([ws.mean(axis=1)[None], random])
            if len(_FLOORS) > 4096:
                _FLOORS.clear()
            _FLOORS[key] = target_floor(task, target_px, starts).floor_px2
        return _FLOORS[key]

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        mocap = [t.sim.wrist_mocap_for_px(d) for t, d in zip(self.tasks, desired_px, strict=True)]
        sims = [t.sim for t in self.tasks]
        step_period(sims, mocap, self.tasks[0].nsub, self._pool, self._thread_data)
        for i, task in enumerate(self.tasks):
            task.check_valid(f"tissue {i} at step {self._steps[i] + 1}")
        return np.linalg.norm(self._wrist_px() - desired_px, axis=-1)

    def _read(self) -> dict[str, np.ndarray]:
        out = {
            "tissue_px": np.stack([t.sim.tissue_px() for t in self.tasks]),
            "robot_px": self._wrist_px(),
        }
        if self.from_pixels:
            out["pixels"] = np.stack([t.sim.render() for t in self.tasks])
        return out

    def close(self, *, raise_if_closed: bool = True) -> None:
        for task in getattr(self, "tasks", []):
            task.sim.close()
        if getattr(self, "_pool", None) is not None:
            self._pool.close()
            self._pool = None
        super().close(raise_if_closed=raise_if_closed)
