"""TorchRL environment over the simulated tissue task."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import mujoco.rollout
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tissuerl.costs import is_success, total_error
from tissuerl.envs.sim import step_period
from tissuerl.envs.task import TissueConfig, TissueTask

if TYPE_CHECKING:
    from tissuerl.vision import TrackerConfig

__all__ = ["TissueEnv"]


class TissueEnv(EnvBase):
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
    tissue points' settled positions for a uniformly random wrist placement in the workspace.

    ## Episode End
    ``terminated`` when the total error falls below ``success_px2`` (50 px²); ``truncated``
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
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1:
            raise ValueError(f"TissueEnv supports batch_size () or [B], got {tuple(batch_size)}")
        super().__init__(device=device, batch_size=batch_size)
        self.config = config if config is not None else TissueConfig()
        if obs_source not in ("state", "vision"):
            raise ValueError(f"obs_source must be 'state' or 'vision', got {obs_source!r}")
        self.obs_source = obs_source
        self.from_pixels = from_pixels or obs_source == "vision"
        self._vision = None
        if obs_source == "vision":
            # Imported here so that state-only use never loads the vision stack.
            from tissuerl.vision import TrackerConfig as _TrackerConfig
            from tissuerl.vision import VisionTransform

            tracker_config = tracker_config or _TrackerConfig.for_counts(
                self.config.num_points, self.config.num_arms
            )
            self._vision = VisionTransform(tracker_config, expected_from="state")
        n = batch_size.numel()
        self.tasks = [TissueTask(self.config) for _ in range(n)]
        self._steps = np.zeros(n, dtype=np.int64)
        self._targets = np.stack([t.rest_tissue_px for t in self.tasks])
        self._last_clipped = np.zeros((n, self.num_arms), dtype=bool)
        self._last_residual = np.zeros((n, self.num_arms))
        self._pool = None
        self._thread_data = None
        if n > 1 and num_threads > 1:
            self._pool = mujoco.rollout.Rollout(nthread=num_threads)
            self._thread_data = [mujoco.MjData(self.tasks[0].sim.model) for _ in range(num_threads)]
        self._rng = np.random.default_rng(seed)
        self._make_specs()

    # -- public helpers ----------------------------------------------------------------------
    @property
    def num_points(self) -> int:
        """Number of tissue points."""
        return self.config.num_points

    @property
    def num_arms(self) -> int:
        """Number of arms."""
        return self.config.num_arms

    @property
    def workspace_px(self) -> torch.Tensor:
        """Per-arm wrist workspace ``[A, 2, 2]`` = ``[[u_min, v_min], [u_max, v_max]]``, pixels.

        With grasp randomisation each tissue has its own; this is the first tissue's.
        """
        return torch.as_tensor(self.tasks[0].workspace_px, dtype=torch.float32)

    def project(self, points_xyz: np.ndarray) -> np.ndarray:
        """Exact pinhole projection of world points (metres, ``[..., 3]``) to pixels."""
        return self.tasks[0].sim.camera.project(points_xyz)

    def render(self, index: int = 0) -> np.ndarray:
        """Render tissue ``index``'s camera: ``[H, W, 3]`` uint8 RGB."""
        return self.tasks[index].sim.render()

    # -- specs -------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        bs = self.batch_size
        p, a = self.num_points, self.num_arms
        cfg = self.config
        obs = Composite(
            tissue_px=Unbounded(shape=(*bs, p, 2), dtype=torch.float32),
            robot_px=Unbounded(shape=(*bs, a, 2), dtype=torch.float32),
            target_px=Unbounded(shape=(*bs, p, 2), dtype=torch.float32),
            error_px2=Unbounded(shape=(*bs, 1), dtype=torch.float32),
            clipped=Bounded(low=0, high=1, shape=(*bs, a), dtype=torch.bool),
            servo_residual_px=Unbounded(shape=(*bs, a), dtype=torch.float32),
            shape=bs,
        )
        if self.from_pixels:
            obs["pixels"] = Bounded(
                low=0,
                high=255,
                shape=(*bs, cfg.image_height, cfg.image_width, 3),
                dtype=torch.uint8,
            )
        if self._vision is not None:
            obs = self._vision.transform_observation_spec(obs)
        self.observation_spec = obs
        self.action_spec = Bounded(
            low=-cfg.max_step_px, high=cfg.max_step_px, shape=(*bs, a, 2), dtype=torch.float32
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=bs
        )

    # -- EnvBase hooks -----------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = len(self.tasks)
        mask = np.ones(n, dtype=bool)
        given = None
        if tensordict is not None:
            if "_reset" in tensordict:
                mask = tensordict.get("_reset").reshape(n, -1).any(-1).cpu().numpy()
            if "target_px" in tensordict:
                given = tensordict.get("target_px").reshape(n, self.num_points, 2)
                given = given.detach().cpu().double().numpy()
        for i in np.flatnonzero(mask):
            task = self.tasks[i]
            task.initialize_episode(self._rng)
            if given is not None:
                self._targets[i] = given[i]
            else:
                self._targets[i] = task.sample_target(self._rng)
            self._steps[i] = 0
            self._last_clipped[i] = False
            self._last_residual[i] = 0.0
        obs = self._observation(done=False)
        if self._vision is not None:
            reset_in = TensorDict(
                {"_reset": torch.as_tensor(mask).reshape(*self.batch_size, 1)},
                batch_size=self.batch_size,
            )
            obs = self._vision._reset(reset_in, obs)
        return obs

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n, a = len(self.tasks), self.num_arms
        action = tensordict.get("action").reshape(n, a, 2).detach().cpu().double().numpy()
        if not np.all(np.isfinite(action)):
            raise ValueError(f"TissueEnv received a non-finite action: {action.tolist()}")
        commands = [task.command(action[i]) for i, task in enumerate(self.tasks)]
        step_period(
            [t.sim for t in self.tasks],
            [c.mocap for c in commands],
            self.tasks[0].nsub,
            self._pool,
            self._thread_data,
        )
        for i, (task, cmd) in enumerate(zip(self.tasks, commands, strict=True)):
            task.check_valid(f"tissue {i} at step {self._steps[i] + 1}")
            self._last_clipped[i] = cmd.clipped
            self._last_residual[i] = np.linalg.norm(task.sim.wrist_px() - cmd.wrist_px, axis=-1)
        self._steps += 1
        obs = self._observation(done=True)
        return obs if self._vision is None else self._vision(obs)

    def _observation(self, done: bool) -> TensorDictBase:
        tissue = np.stack([t.sim.tissue_px() for t in self.tasks])
        robot = np.stack([t.sim.wrist_px() for t in self.tasks])
        f32 = dict(dtype=torch.float32, device=self.device)
        tissue_t = torch.as_tensor(tissue, **f32)
        target_t = torch.as_tensor(self._targets, **f32)
        error = total_error(tissue_t, target_t).unsqueeze(-1)
        bs = self.batch_size
        out = {
            "tissue_px": tissue_t.reshape(*bs, self.num_points, 2),
            "robot_px": torch.as_tensor(robot, **f32).reshape(*bs, self.num_arms, 2),
            "target_px": target_t.reshape(*bs, self.num_points, 2),
            "error_px2": error.reshape(*bs, 1),
            "clipped": torch.as_tensor(self._last_clipped, device=self.device).reshape(
                *bs, self.num_arms
            ),
            "servo_residual_px": torch.as_tensor(self._last_residual, **f32).reshape(
                *bs, self.num_arms
            ),
        }
        if self.from_pixels:
            frames = np.stack([t.sim.render() for t in self.tasks])
            out["pixels"] = torch.as_tensor(frames, device=self.device).reshape(
                *bs, *frames.shape[1:]
            )
        terminated = is_success(error, self.config.success_px2)
        truncated = torch.as_tensor(self._steps >= self.config.max_steps, device=self.device)
        truncated = truncated.unsqueeze(-1)
        if not done:
            terminated = torch.zeros_like(terminated)
            truncated = torch.zeros_like(truncated)
        out["reward"] = -error.reshape(*bs, 1)
        out["terminated"] = terminated.reshape(*bs, 1)
        out["truncated"] = truncated.reshape(*bs, 1)
        out["done"] = (terminated | truncated).reshape(*bs, 1)
        if not done:
            del out["reward"]
        return TensorDict(out, batch_size=bs, device=self.device)

    def close(self, *, raise_if_closed: bool = True) -> None:
        for task in getattr(self, "tasks", []):
            task.sim.close()
        if getattr(self, "_pool", None) is not None:
            self._pool.close()
            self._pool = None
        super().close(raise_if_closed=raise_if_closed)
