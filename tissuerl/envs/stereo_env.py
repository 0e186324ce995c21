"""The 3-D tissue seen by a stereo camera: a MuJoCo backend of the task contract in millimetres."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from tissuerl.envs.contract import TaskEnv
from tissuerl.envs.sim3d import stereo_cameras
from tissuerl.envs.task3d import Tissue3DConfig, Tissue3DTask

if TYPE_CHECKING:
    from tissuerl.envs.camera import PinholeCamera
    from tissuerl.vision import StereoCalibration, StereoConfig

__all__ = [
    "VIEWS",
    "StereoTissueEnv",
    "stereo_tracking_specs",
    "stereo_view_specs",
    "task_stereo_calibration",
    "task_stereo_config",
]

#: The stereo camera's views, in the order of every per-view key.
VIEWS = ("left", "right")


class StereoTissueEnv(TaskEnv):
    """Lift, lower and slide a tissue sheet so that four marked points reach 3-D targets.

    ## Description
    A tissue sheet (a MuJoCo lattice of point masses and springs) lies under gravity on a
    support, attached along one edge and hanging over the support's far edge; two grippers
    hold it at two patches and move freely in 3-D. A stereo camera (two parallel views with a
    known baseline, :class:`~tissuerl.envs.scene3d.Scene3DConfig`) looks down on it.
    Positions are millimetres in the left camera's OpenCV frame (:data:`~tissuerl.frames.CAMERA`:
    x right, y down, z forward, so lifting towards the camera is -z).

    ## Action Space
    ``action`` ``[*B, A, 3]`` float32 mm, ``Bounded`` to ``+-max_step_mm``: each wrist's
    desired displacement over one control period, clipped into its workspace box (reported in
    ``clipped``); a gripper is also kept above the support.

    ## Observation Space
    - ``tissue_mm`` ``[*B, P, 3]``, ``robot_mm`` ``[*B, A, 3]``, ``target_mm`` ``[*B, P, 3]``:
      positions, mm (camera frame); ``error_mm2`` ``[*B, 1]``: total error, mm².
    - ``tissue_px_left``, ``tissue_px_right`` ``[*B, P, 2]`` and ``robot_px_left``,
      ``robot_px_right`` ``[*B, A, 2]``: the same points in each view, pixels.
    - ``clipped`` ``[*B, A]`` and ``servo_residual_mm`` ``[*B, A]`` as in the 2-D task.
    - ``pixels`` (left view) and ``pixels_right`` ``[*B, H, W, 3]`` uint8 with
      ``from_pixels=True`` (the renderer's fast look: spring tendons hidden, markers exact).
    - With ``obs_source="vision"``, positions are what :class:`~tissuerl.vision.StereoTracker`
      tracks in the rendered pair (segmentation in each view, epipolar matching,
      triangulation, a 3-D Kalman filter), the per-view pixels are its estimates' projections,
      and ``tissue_found`` ``[*B, P]``, ``robot_found`` ``[*B, A]`` (triangulated this pair)
      and ``tracking_ok`` ``[*B, 1]`` are added. ``error_mm2``, the reward and termination
      stay the simulator's ground truth.

    ## Reward, episode end
    ``-error_mm2``; ``terminated`` below ``success_mm2`` (4 mm²), ``truncated`` after
    ``max_steps``.

    Args:
        config: task configuration (``Tissue3DConfig()`` by default).
        from_pixels: also render both views into ``pixels`` and ``pixels_right``.
        obs_source: ``"state"`` (the simulator's positions) or ``"vision"`` (tracked in
            the rendered stereo pair).
        stereo_config: the stereo tracker's settings for ``obs_source="vision"`` (default:
            green tissue points and blue wrists sized for this camera, counts from the task).
        batch_size: ``()`` or ``[B]``.
        seed: seed of the environment's random generator.
        device: torch device of the outputs.

    Examples:
        >>> env = StereoTissueEnv(seed=0)
        >>> env.reset()["tissue_mm"].shape
        torch.Size([4, 3])
    """

    renders = True
    # It reads its own markers (exact, or tracked in both views): the contract's single-view
    # VisionTransform does not apply.
    tracks_itself = True

    def __init__(
        self,
        config: Tissue3DConfig | None = None,
        *,
        from_pixels: bool = False,
        obs_source: str = "state",
        stereo_config: StereoConfig | None = None,
        batch_size: tuple[int, ...] | torch.Size = (),
        seed: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.config = config if config is not None else Tissue3DConfig()
        super().__init__(
            self.config,
            from_pixels=from_pixels,
            obs_source=obs_source,
            batch_size=batch_size,
            seed=seed,
            device=device,
        )
        n = self.batch_size.numel()
        self.tasks = [Tissue3DTask(self.config) for _ in range(n)]
        self._targets[:] = np.stack([t.rest_tissue_mm for t in self.tasks])
        self._trackers = []
        if obs_source == "vision":
            from tissuerl.vision import StereoTracker

            config = stereo_config if stereo_config is not None else self.default_stereo_config()
            self._trackers = [StereoTracker(self.stereo_calibration(), config) for _ in range(n)]
        self._make_specs()

    def _make_specs(self) -> None:
        super()._make_specs()
        size = (self.config.image_height, self.config.image_width) if self.from_pixels else None
        obs = self.observation_spec
        obs.update(stereo_view_specs(self.batch_size, self.num_points, self.num_arms, size))
        self.observation_spec = obs

    def _tracking_specs(self) -> Composite:
        return stereo_tracking_specs(self.batch_size, self.num_points, self.num_arms)

    def stereo_calibration(self) -> StereoCalibration:
        """The stereo camera in OpenCV's form, the left camera the reference (positions are
        millimetres in its frame): what a demonstration's sidecar names and the tracker uses
        (:func:`task_stereo_calibration` of the config)."""
        return _calibration(self.cameras, self.config)

    def default_stereo_config(self) -> StereoConfig:
        """The stereo tracker's settings for this camera (:func:`task_stereo_config`)."""
        return task_stereo_config(self.config)

    @property
    def cameras(self):
        """The (left, right) :class:`~tissuerl.envs.PinholeCamera` pair."""
        return self.tasks[0].sim.cameras

    def render(self, index: int = 0, view: str = "left") -> np.ndarray:
        """Render tissue ``index``'s view ``"left"`` or ``"right"``: ``[H, W, 3]`` uint8."""
        return self.tasks[index].sim.render(view)

    def true_tissue_mm(self) -> np.ndarray:
        """The simulator's tissue points now, mm ``[*B, P, 3]`` (the ground truth)."""
        out = np.stack([t.sim.tissue_mm() for t in self.tasks])
        return out.reshape(*self.batch_size, *out.shape[1:])

    # -- the backend: MuJoCo tissues -----------------------------------------------------------
    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        task = self.tasks[index]
        task.initialize_episode(rng)
        if self._trackers:  # the tracker starts from the known starting state, as in 2-D
            self._trackers[index].reset(
                expected_mm={"tissue": task.sim.tissue_mm(), "robot": task.sim.wrist_mm()}
            )

    def _workspaces(self) -> np.ndarray:
        return np.stack([t.workspace_mm for t in self.tasks])

    def _wrist_px(self) -> np.ndarray:  # the contract's name; millimetres in this frame
        return np.stack([t.sim.wrist_mm() for t in self.tasks])

    def _target_placement(self, index: int, rng: np.random.Generator) -> np.ndarray:
        return self.tasks[index].target_placement(rng, self.target_margin_px)

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        return self.tasks[index].settled_tissue(wrist_px)

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        # TissueSim3D.move_wrists raises TissueSimulationError itself on diverged physics
        period = self.config.control_period
        moves = zip(self.tasks, desired_px, strict=True)
        return np.stack([task.sim.move_wrists(desired, period) for task, desired in moves])

    def _read(self) -> dict[str, np.ndarray]:
        sims = [t.sim for t in self.tasks]
        rendering = self.from_pixels or bool(self._trackers)
        pairs = [s.render_pair(fast=True) for s in sims] if rendering else None
        if self._trackers:
            out = self._tracked(pairs)
        else:
            out = {
                "tissue_mm": np.stack([s.tissue_mm() for s in sims]),
                "robot_mm": np.stack([s.wrist_mm() for s in sims]),
            }
            for view in VIEWS:
                for name, read in (("tissue", "tissue_px"), ("robot", "wrist_px")):
                    px = [getattr(s, read)(view) for s in sims]
                    out[f"{name}_px_{view}"] = np.stack(px).astype(np.float32)
        if self.from_pixels:
            out["pixels"] = np.stack([left for left, _ in pairs])
            out["pixels_right"] = np.stack([right for _, right in pairs])
        return out

    def _tracked(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
        """What the stereo trackers see in the rendered pairs (and the truth to judge by)."""
        seen = [tracker.update(*pair) for tracker, pair in zip(self._trackers, pairs, strict=True)]
        out = {
            "tissue_mm": np.stack([o.tissue_mm for o in seen]),
            "robot_mm": np.stack([o.robot_mm for o in seen]),
            "tissue_found": np.stack([o.triangulated["tissue"] for o in seen]),
            "robot_found": np.stack([o.triangulated["robot"] for o in seen]),
            "tracking_ok": np.array([[o.tracking_ok] for o in seen]),
            "true_tissue": np.stack([t.sim.tissue_mm() for t in self.tasks]),
        }
        for view in VIEWS:
            for name in ("tissue", "robot"):
                px = [getattr(o, f"{name}_px_{view}") for o in seen]
                out[f"{name}_px_{view}"] = np.stack(px).astype(np.float32)
        return out

    def close(self, *, raise_if_closed: bool = True) -> None:
        for task in getattr(self, "tasks", []):
            task.sim.close()
        super().close(raise_if_closed=raise_if_closed)


def stereo_view_specs(
    batch_size: torch.Size, num_points: int, num_arms: int, image_hw: tuple[int, int] | None
) -> Composite:
    """What a stereo observation adds to the contract's specs (any backend seen by a stereo
    camera: the simulator, a robot): ``tissue_px_left``, ``tissue_px_right`` ``[*B, P, 2]``,
    ``robot_px_left``, ``robot_px_right`` ``[*B, A, 2]`` pixels, and with ``image_hw``
    (height, width) ``pixels_right`` ``[*B, H, W, 3]`` uint8."""
    bs = torch.Size(batch_size)
    specs = {}
    for view in VIEWS:
        specs[f"tissue_px_{view}"] = Unbounded(shape=(*bs, num_points, 2), dtype=torch.float32)
        specs[f"robot_px_{view}"] = Unbounded(shape=(*bs, num_arms, 2), dtype=torch.float32)
    if image_hw is not None:
        shape = (*bs, *image_hw, 3)
        specs["pixels_right"] = Bounded(low=0, high=255, shape=shape, dtype=torch.uint8)
    return Composite(specs, shape=bs)


def stereo_tracking_specs(batch_size: torch.Size, num_points: int, num_arms: int) -> Composite:
    """What stereo tracking adds: ``tissue_found`` ``[*B, P]``, ``robot_found`` ``[*B, A]``
    (triangulated this pair) and ``tracking_ok`` ``[*B, 1]``, bool."""
    bs = torch.Size(batch_size)
    flags = {"tissue_found": (num_points,), "robot_found": (num_arms,), "tracking_ok": (1,)}
    specs = {k: Categorical(2, shape=(*bs, *s), dtype=torch.bool) for k, s in flags.items()}
    return Composite(specs, shape=bs)


def task_stereo_calibration(config: Tissue3DConfig) -> StereoCalibration:
    """A 3-D task's stereo camera in OpenCV's form, the left camera the reference, from its
    scene alone (the model compiled, nothing simulated): the calibration its env's tracker,
    its demonstrations and the robot side of the fake Raven track with.

    Examples:
        >>> task_stereo_calibration(Tissue3DConfig()).baseline_mm
        8.0
    """
    return _calibration(stereo_cameras(config.scene), config)


def task_stereo_config(config: Tissue3DConfig) -> StereoConfig:
    """Green tissue points and blue wrists, each class's blob areas sized for a 3-D task's
    camera: from a third of its sphere's image at the farthest depth it can reach (partly
    hidden) to twice its image at the nearest (lifted towards the camera)."""
    import dataclasses

    from tissuerl.vision import StereoConfig, TrackerConfig

    scene = config.scene
    near_m = scene.camera_height_m - scene.wrist_height_m - config.lift_mm / 1000 - 0.01
    far_m = scene.camera_height_m + scene.overhang_m + 0.01  # the flap hangs below the top
    base = TrackerConfig.for_counts(config.num_points, config.num_arms)
    classes = []
    radii = (scene.marker_radius_m, scene.wrist_radius_m)  # tissue, robot
    for cls, radius_m in zip(base.classes, radii, strict=True):
        area = [np.pi * (scene.focal_px * radius_m / z) ** 2 for z in (far_m, near_m)]
        classes.append(dataclasses.replace(cls, min_area_px=area[0] / 3, max_area_px=2 * area[1]))
    return StereoConfig(tracker=dataclasses.replace(base, classes=tuple(classes)))


def _calibration(
    cameras: tuple[PinholeCamera, PinholeCamera], config: Tissue3DConfig
) -> StereoCalibration:
    from tissuerl.vision import StereoCalibration

    poses = [(c.intrinsic_matrix(), *c.world_to_camera()) for c in cameras]
    size = (config.image_width, config.image_height)
    return StereoCalibration.from_poses(*poses[0], *poses[1], size)
