"""The task contract every tissuerl backend shares: specs, reward, episode end, action handling.

One place owns what "the tissue task" means to a model, a planner or a learning loop: the
keys and specs of the observation and action, the reward (minus the total error), termination
below ``success_px2`` and truncation after ``max_steps``, the action bound and the workspace
clip, reachable target sampling and the vision option. A backend supplies only what differs:
how the wrists are moved and how markers and wrists are observed (simulated physics in
:class:`~tissuerl.envs.TissueEnv`, a robot over ROS in ``tissuerl.hardware.RavenEnv``, a
kinematic toy in :class:`~tissuerl.envs.KinematicEnv`). The split follows dm_control's
physics/task/environment and TorchRL's narrow ``_reset``/``_step`` interface: a backend
implements five small hooks (see :class:`TaskEnv`) and never builds a spec or a reward.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tissuerl.costs import is_success, total_error
from tissuerl.envs.spec import TaskSpec, bound_and_clip
from tissuerl.frames import Frame

if TYPE_CHECKING:
    from tissuerl.vision import TrackerConfig

__all__ = ["OBS_SOURCES", "TaskEnv", "TaskSpec", "bound_and_clip"]

OBS_SOURCES = ("state", "vision")


class TaskEnv(EnvBase):
    """The tissue task over any backend: one spec, one reward, one episode logic.

    Subclasses are backends. They call ``super().__init__`` with their :class:`TaskSpec` (or a
    config that has its fields) and implement:

    - ``_start_episode(index, rng)``: put tissue ``index`` in its starting state.
    - ``_wrist_px()``: current wrist pixels ``[n, A, 2]``, what actions are relative to.
    - ``_move_wrists(desired_px)``: carry out one control period towards ``[n, A, 2]`` desired
      wrist pixels; return each wrist's distance from its desired pixel after it, ``[n, A]``.
    - ``_read()``: ``{"tissue_px": [n, P, 2], "robot_px": [n, A, 2]}`` numpy pixels, plus
      ``"pixels"`` ``[n, H, W, 3]`` uint8 when rendering, ``"lost"`` ``[n]`` bool to truncate
      an episode, and the tracking keys when the backend tracks markers itself (a simulator
      that tracks its own frames adds ``"true_tissue"``, the exact positions: the error, the
      reward and termination are then judged on them, as for the contract's own vision).
    - ``_workspaces()``: per tissue and arm wrist squares ``[n, A, 2, 2]`` pixels.

    and, for reachable targets, ``_settled_tissue(wrist_px, index)``: where the tissue points
    settle with the wrists held at ``[A, 2]`` pixels (the episode's state left untouched, or
    restored). Where targets may be unreachable, ``_target_floor(target_px, index)`` returns the
    best total error the wrists can reach for a target (px²); the episode then succeeds below
    that floor plus ``success_px2`` (:attr:`episode_success_px2`). Class attributes: ``renders``
    (the backend can fill ``pixels``, which makes ``obs_source="vision"`` available by tracking
    them), ``tracks_itself`` (its positions are already a tracker's, as on a robot),
    ``target_margin_px`` (sampled wrist placements stay this far inside the squares); instance
    attribute ``target_draw``: ``"settled"`` (default targets are reachable) or
    ``"per_point"`` (each point's target from its own wrist placement, as the paper's, which
    two arms cannot always reach together).

    The shapes above are the image frame's. A task in another frame (``spec.frame``, e.g.
    :data:`~tissuerl.frames.CAMERA`) uses its keys (``tissue_mm``, ``robot_mm``,
    ``target_mm``, ``error_mm2``, ``servo_residual_mm``), ``D = frame.dim`` coordinates where
    the image has 2 (workspaces ``[n, A, 2, D]``), and the frame's unit where these say pixels.

    Args:
        spec: the task's counts, bounds, timing and thresholds (any config with those fields).
        from_pixels: also return camera frames in ``pixels``.
        obs_source: ``"state"`` (the backend's marker positions) or ``"vision"`` (markers
            tracked in the frames by :class:`~tissuerl.vision.VisionTransform`).
        tracker_config: tracker settings for ``obs_source="vision"`` (default: green tissue
            points, blue wrists, counts from the spec).
        batch_size: ``()`` or ``[B]``.
        seed: seed of the env's random generator (episode starts and targets).
        device: torch device of the outputs.
    """

    renders = False
    tracks_itself = False
    target_margin_px = 0.0
    target_draw = "settled"

    def __init__(
        self,
        spec: Any,
        *,
        from_pixels: bool = False,
        obs_source: str = "state",
        tracker_config: TrackerConfig | None = None,
        batch_size: tuple[int, ...] | torch.Size = (),
        seed: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        batch_size = torch.Size(batch_size)
        name = type(self).__name__
        if len(batch_size) > 1:
            raise ValueError(f"{name} supports batch_size () or [B], got {tuple(batch_size)}")
        if obs_source not in OBS_SOURCES:
            raise ValueError(f"obs_source must be one of {OBS_SOURCES}, got {obs_source!r}")
        if obs_source == "vision" and not (self.renders or self.tracks_itself):
            raise ValueError(f"{name} draws no camera frames: use obs_source='state'")
        if from_pixels and not (self.renders or self.tracks_itself):
            raise ValueError(f"{name} draws no camera frames: from_pixels is not available")
        super().__init__(device=device, batch_size=batch_size)
        self.task_spec = TaskSpec.of(spec)
        self.obs_source = obs_source
        self.from_pixels = from_pixels or (obs_source == "vision" and not self.tracks_itself)
        self._vision = None
        self._tracker_config = tracker_config
        if obs_source == "vision" and not self.tracks_itself:
            from tissuerl.vision import VisionTransform  # state-only use never loads vision

            self._vision = VisionTransform(self.tracker_config, expected_from="state")
        n = batch_size.numel()
        s = self.task_spec
        self._steps = np.zeros(n, dtype=np.int64)
        self._targets = np.zeros((n, s.num_points, s.frame.dim))
        self._clipped = np.zeros((n, s.num_arms), dtype=bool)
        self._residual = np.zeros((n, s.num_arms))
        self._floor = np.zeros(n)
        self._rng = np.random.default_rng(seed)

    # -- what backends share -------------------------------------------------------------
    @property
    def frame(self) -> Frame:
        """Where positions and actions live (the spec's; image pixels by default)."""
        return self.task_spec.frame

    @property
    def num_points(self) -> int:
        """Number of tissue points."""
        return self.task_spec.num_points

    @property
    def num_arms(self) -> int:
        """Number of arms."""
        return self.task_spec.num_arms

    @property
    def tracker_config(self) -> TrackerConfig:
        """The marker tracker's settings for vision (default colours, the spec's counts)."""
        if self._tracker_config is None:
            from tissuerl.vision import TrackerConfig

            self._tracker_config = TrackerConfig.for_counts(
                self.num_points, self.num_arms, area_scale=self.marker_area_scale
            )
        return self._tracker_config

    @property
    def marker_area_scale(self) -> float:
        """How much larger (in area) markers appear than in the paper's camera; the default
        tracker's blob-area limits follow it. A backend with another camera overrides it."""
        return 1.0

    @property
    def workspace_px(self) -> torch.Tensor:
        """Per-arm wrist workspace ``[A, 2, 2]`` = ``[[u_min, v_min], [u_max, v_max]]``, pixels.

        With per-episode grasp randomisation each tissue has its own; this is the first one's.
        """
        return torch.as_tensor(self._workspaces()[0], dtype=torch.float32)

    def command(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Desired wrist pixels ``[n, A, 2]`` and ``clipped`` ``[n, A]`` for ``[n, A, 2]`` moves."""
        return bound_and_clip(
            self._wrist_px(), action, self.task_spec.max_step_px, self._workspaces()
        )

    @property
    def episode_success_px2(self) -> torch.Tensor:
        """Each tissue's success threshold this episode, px², ``[*B]``: ``success_px2`` plus
        the target's floor (the best error reachable; 0 for reachable targets)."""
        thresholds = self.task_spec.success_px2 + self._floor
        return torch.as_tensor(thresholds, dtype=torch.float32).reshape(self.batch_size)

    @property
    def target_floor_px2(self) -> torch.Tensor:
        """Each tissue's target floor this episode, px², ``[*B]`` (0: reachable)."""
        return torch.as_tensor(self._floor, dtype=torch.float32).reshape(self.batch_size)

    def sample_target(
        self,
        rng: np.random.Generator | int | None = None,
        *,
        index: int = 0,
        draw: str | None = None,
    ) -> torch.Tensor:
        """A target from the tissue's own response to random wrist placements.

        ``"settled"``: where the tissue points settle for one wrist placement, uniform in the
        workspace squares (``target_margin_px`` inside): reachable by construction.
        ``"per_point"``: each point's target is where that point settles for a placement of
        its own, as the paper's predetermined targets, which two arms cannot always reach
        together. The backend reports where the tissue settles (a simulator on a saved and
        restored state, a robot by driving there and back).

        Args:
            rng: a generator, a seed, or None for the env's own generator.
            index: which tissue of a batch.
            draw: ``"settled"`` or ``"per_point"`` (default: the env's ``target_draw``).

        Returns:
            Target tissue-point pixels ``[P, 2]``, float32.
        """
        draw = self.target_draw if draw is None else draw
        if draw not in ("settled", "per_point"):
            raise ValueError(f"draw must be 'settled' or 'per_point', got {draw!r}")
        if rng is None:
            rng = self._rng
        elif not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        if draw == "settled":
            wrist = self._target_placement(index, rng)
            return torch.as_tensor(self._settled_tissue(wrist, index), dtype=torch.float32)
        target = np.empty((self.num_points, self.frame.dim))
        for p in range(self.num_points):
            wrist = self._target_placement(index, rng)
            target[p] = self._settled_tissue(wrist, index)[p]
        return torch.as_tensor(target, dtype=torch.float32)

    def _target_placement(self, index: int, rng: np.random.Generator) -> np.ndarray:
        """A random wrist placement ``[A, D]`` for a sampled target: uniform in the
        workspaces, ``target_margin_px`` inside (a backend may draw its own)."""
        ws = self._workspaces()[index]
        m = self.target_margin_px
        return rng.uniform(ws[:, 0] + m, ws[:, 1] - m)

    # -- specs -----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        """Declare the contract's specs; call once at the end of a backend's ``__init__``."""
        bs, s, f = self.batch_size, self.task_spec, self.frame
        p, a, d = s.num_points, s.num_arms, f.dim
        obs = Composite(
            {
                f.tissue_key: Unbounded(shape=(*bs, p, d), dtype=torch.float32),
                f.robot_key: Unbounded(shape=(*bs, a, d), dtype=torch.float32),
                f.target_key: Unbounded(shape=(*bs, p, d), dtype=torch.float32),
                f.error_key: Unbounded(shape=(*bs, 1), dtype=torch.float32),
                "clipped": Bounded(low=0, high=1, shape=(*bs, a), dtype=torch.bool),
                f.residual_key: Unbounded(shape=(*bs, a), dtype=torch.float32),
            },
            shape=bs,
        )
        if self.from_pixels:
            shape = (*bs, s.image_height, s.image_width, 3)
            obs["pixels"] = Bounded(low=0, high=255, shape=shape, dtype=torch.uint8)
        if self.obs_source == "vision":
            obs.update(self._tracking_specs())
        self.observation_spec = obs
        self.action_spec = Bounded(
            low=-s.max_step_px, high=s.max_step_px, shape=(*bs, a, d), dtype=torch.float32
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=bs
        )

    def _tracking_specs(self) -> Composite:
        """The specs of what vision adds (the single-view tracker's keys; a backend that
        tracks otherwise, e.g. in a stereo pair, declares its own)."""
        from tissuerl.vision import tracking_specs

        return tracking_specs(self.tracker_config, self.batch_size)

    # -- EnvBase hooks ---------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.batch_size.numel()
        mask = np.ones(n, dtype=bool)
        given = None
        if tensordict is not None:
            if "_reset" in tensordict.keys():  # noqa: SIM118 - a TensorDict
                mask = tensordict.get("_reset").reshape(n, -1).any(-1).cpu().numpy()
            key = self.frame.target_key
            if key in tensordict.keys():  # noqa: SIM118 - a TensorDict
                given = tensordict.get(key).reshape(n, self.num_points, self.frame.dim)
                given = given.detach().cpu().double().numpy()
        for i in np.flatnonzero(mask):
            self._start_episode(int(i), self._rng)
            if given is not None:
                self._targets[i] = given[i]
            else:
                self._targets[i] = self._default_target(int(i))
            self._floor[i] = self._target_floor(self._targets[i], int(i))
            self._steps[i] = 0
            self._clipped[i] = False
            self._residual[i] = 0.0
        obs = self._observation(done=False)
        if self._vision is not None:
            flags = torch.as_tensor(mask).reshape(*self.batch_size, 1)
            reset_in = TensorDict({"_reset": flags}, batch_size=self.batch_size)
            obs = self._vision._reset(reset_in, obs)
        return obs

    def _default_target(self, index: int) -> np.ndarray:
        """The target of an episode whose reset input gives none: a sampled reachable one."""
        return self.sample_target(self._rng, index=index).double().numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self.batch_size.numel()
        action = tensordict.get("action").reshape(n, self.num_arms, self.frame.dim)
        action = action.detach().cpu().double().numpy()
        if not np.all(np.isfinite(action)):
            name = type(self).__name__
            raise ValueError(f"{name} received a non-finite action: {action.tolist()}")
        desired, clipped = self.command(action)
        self._residual = np.asarray(self._move_wrists(desired), dtype=np.float64).reshape(n, -1)
        self._clipped = clipped
        self._steps += 1
        obs = self._observation(done=True)
        return obs if self._vision is None else self._vision(obs)

    def _observation(self, done: bool) -> TensorDictBase:
        bs, s, f = self.batch_size, self.task_spec, self.frame
        p, a, d = s.num_points, s.num_arms, f.dim
        seen = self._read()
        f32 = dict(dtype=torch.float32, device=self.device)
        tissue = torch.as_tensor(np.asarray(seen.pop(f.tissue_key)), **f32).reshape(*bs, p, d)
        robot = torch.as_tensor(np.asarray(seen.pop(f.robot_key)), **f32).reshape(*bs, a, d)
        target = torch.as_tensor(self._targets, **f32).reshape(*bs, p, d)
        truth = seen.pop("true_tissue", None)
        judged = tissue if truth is None else torch.as_tensor(truth, **f32).reshape(*bs, p, d)
        error = total_error(judged, target).unsqueeze(-1)
        lost = np.asarray(seen.pop("lost", np.zeros(bs.numel(), bool)), dtype=bool)
        out = {
            f.tissue_key: tissue,
            f.robot_key: robot,
            f.target_key: target,
            f.error_key: error,
            # a copy: a bool array would share memory, and later steps reuse the buffer
            "clipped": torch.tensor(self._clipped, device=self.device).reshape(*bs, a),
            f.residual_key: torch.as_tensor(self._residual, **f32).reshape(*bs, a),
        }
        pixels = seen.pop("pixels", None)
        if self.from_pixels:
            frames = torch.as_tensor(np.asarray(pixels), device=self.device)
            out["pixels"] = frames.reshape(*bs, *frames.shape[-3:])
        for key, value in seen.items():  # a self-tracking backend's tracking keys
            value = torch.as_tensor(np.asarray(value), device=self.device)
            out[key] = value.reshape(*bs, *value.shape[1:])
        flags = {
            "terminated": is_success(error, self.episode_success_px2.reshape(*bs, 1)),
            "truncated": torch.as_tensor((self._steps >= s.max_steps) | lost).reshape(*bs, 1),
        }
        for key, flag in flags.items():
            out[key] = (flag & done).to(self.device).reshape(*bs, 1)
        out["done"] = out["terminated"] | out["truncated"]
        if done:
            out["reward"] = -error
        return TensorDict(out, batch_size=bs, device=self.device)

    # -- what a backend supplies -----------------------------------------------------------
    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def _wrist_px(self) -> np.ndarray:
        raise NotImplementedError

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _read(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _workspaces(self) -> np.ndarray:
        raise NotImplementedError

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__name__} cannot sample reachable targets")

    def _target_floor(self, target_px: np.ndarray, index: int) -> float:
        """The best total error reachable for ``target_px`` ``[P, 2]``, px² (0: reachable)."""
        return 0.0
