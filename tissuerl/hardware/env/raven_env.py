"""TorchRL environment over the Raven robot, with the observation and action contract of
:class:`tissuerl.envs.TissueEnv`, so models, planners and demonstrations move between the
simulation and the robot unchanged."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from tissuerl.costs import is_success, total_error
from tissuerl.hardware.control.servo import ServoConfig, VisualServo

__all__ = ["RavenEnv", "RavenEnvConfig", "TrackedCamera"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RavenEnvConfig:
    """Task settings of the robot env (the defaults of :class:`tissuerl.envs.TissueConfig`).

    Args:
        num_points: tissue points ``P``.
        num_arms: arms ``A``.
        max_step_px: action bound, pixels per control period.
        control_period: seconds per step.
        success_px2: episode success below this total error, px².
        max_steps: episode truncation, steps.
        image_width: pixels.
        image_height: pixels.
    """

    num_points: int = 4
    num_arms: int = 2
    max_step_px: float = 10.0
    control_period: float = 0.5
    success_px2: float = 50.0
    max_steps: int = 1000
    image_width: int = 644
    image_height: int = 482


class TrackedCamera:
    """A camera plus a marker tracker; each frame is tracked exactly once.

    Args:
        camera: has ``read(after_s, timeout_s) -> Frame | None`` (e.g.
            :class:`~tissuerl.hardware.camera.RosImageSource`).
        tracker: has ``track(image) -> TrackResult`` (e.g. :class:`tissuerl.vision.MarkerTracker`)
            with ``positions``/``tracking_ok`` and classes ``"tissue"`` and ``"robot"``.

    The instance is a servo :data:`~tissuerl.hardware.servo.WristMeasure`.
    """

    def __init__(self, camera: Any, tracker: Any) -> None:
        self.camera, self.tracker = camera, tracker
        self.result: Any = None
        self.frame: Any = None

    def update(self, after_s: float, timeout_s: float) -> bool:
        """Track the newest frame taken after ``after_s``; False if none came or tracking is lost.

        A frame already tracked is not tracked again (the filters would count it twice).
        """
        frame = self.camera.read(after_s, timeout_s)
        if frame is None:
            return False
        if self.frame is None or frame.seq != self.frame.seq:
            self.frame, self.result = frame, self.tracker.track(frame.image)
        return bool(self.result.tracking_ok)

    def __call__(self, after_s: float, timeout_s: float) -> tuple[np.ndarray | None, float]:
        ok = self.update(after_s, timeout_s)
        when = self.frame.captured_s if self.frame is not None else time.monotonic()
        if not ok:
            return None, when
        # The servo closes its loop on the raw centroids: the Kalman estimate lags a moving
        # wrist, which slows the loop down; the filtered value fills in a missed detection.
        raw = np.asarray(self.result.measured["robot"], dtype=np.float64)
        filtered = np.asarray(self.result.positions["robot"], dtype=np.float64)
        return np.where(np.isfinite(raw), raw, filtered), when


class RavenEnv(EnvBase):
    """Move marked tissue points onto image targets with the Raven, through the camera.

    ## Description
    The robot counterpart of :class:`tissuerl.envs.TissueEnv`. Each step servoes the wrists
    (:class:`~tissuerl.hardware.servo.VisualServo` over a connected
    :class:`~tissuerl.hardware.robot.RavenLink`) to their desired image positions within one
    control period, then observes the markers in the first camera frame taken after the move.

    ## Action Space
    ``action`` ``[A, 2]`` float32 pixels, ``Bounded`` to ``+-max_step_px``: desired image
    displacement of each wrist for one period; desired positions outside the link's image
    workspace square are clipped onto it (``clipped``).

    ## Observation Space
    ``tissue_px`` ``[P, 2]``, ``robot_px`` ``[A, 2]``, ``target_px`` ``[P, 2]``, ``error_px2``
    ``[1]``, ``clipped`` ``[A]`` bool, ``servo_residual_px`` ``[A]``; ``pixels`` ``[H, W, 3]``
    uint8 with ``from_pixels=True``. Positions are the tracker's, pixels.

    ## Reward
    ``-total_error(tissue_px, target_px)``, px².

    ## Starting State
    Whatever the tissue is in: a robot cannot reset it. Reset re-reads the camera and sets the
    target (the input's ``target_px``, else the constructor's).

    ## Episode End
    ``terminated`` below ``success_px2``; ``truncated`` after ``max_steps`` or when tracking is
    lost (the link then holds the robot).

    ## Arguments
    Args:
        link: a connected :class:`~tissuerl.hardware.robot.RavenLink`.
        camera: a frame source with ``read(after_s, timeout_s)``.
        tracker: a marker tracker with ``track(image)``.
        target_px: default target, pixels ``[P, 2]``.
        config: task settings.
        servo_config: servo settings.
        from_pixels: also return the camera frame.
        calibrate: estimate the image Jacobians now (small moves of each arm).
        device: torch device of the outputs.

    Examples:
        >>> camera, tracker = RosImageSource(), MarkerTracker()  # doctest: +SKIP
        >>> env = RavenEnv(link, camera, tracker, target_px=target)  # doctest: +SKIP
        >>> td = env.rollout(10, planner)  # doctest: +SKIP
    """

    def __init__(
        self,
        link: Any,
        camera: Any,
        tracker: Any,
        *,
        target_px: np.ndarray | None = None,
        config: RavenEnvConfig | None = None,
        servo_config: ServoConfig | None = None,
        from_pixels: bool = False,
        calibrate: bool = True,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size())
        self.config = config if config is not None else RavenEnvConfig()
        self.from_pixels = from_pixels
        self.link = link
        self.camera = TrackedCamera(camera, tracker)
        self.servo = VisualServo(link, self.camera, servo_config, num_arms=self.num_arms)
        ws = link.limits.workspace_px
        self._workspace = None if ws is None else np.asarray(ws, dtype=np.float64)
        p = self.num_points
        self._target = np.zeros((p, 2)) if target_px is None else np.asarray(target_px, float)
        self._steps = 0
        self._clipped = np.zeros(self.num_arms, dtype=bool)
        self._residual = np.zeros(self.num_arms)
        self._lost = False
        self._make_specs()
        if calibrate:
            self.servo.calibrate()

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
        """Per-arm wrist workspace ``[A, 2, 2]`` pixels (the link's safety square)."""
        if self._workspace is None:
            cfg = self.config
            full = [[0.0, 0.0], [cfg.image_width - 1.0, cfg.image_height - 1.0]]
            return torch.tensor([full] * self.num_arms, dtype=torch.float32)
        return torch.as_tensor(self._workspace, dtype=torch.float32)

    def _make_specs(self) -> None:
        # The same specs as TissueEnv (a test compares them).
        p, a, cfg = self.num_points, self.num_arms, self.config
        obs = Composite(
            tissue_px=Unbounded(shape=(p, 2), dtype=torch.float32),
            robot_px=Unbounded(shape=(a, 2), dtype=torch.float32),
            target_px=Unbounded(shape=(p, 2), dtype=torch.float32),
            error_px2=Unbounded(shape=(1,), dtype=torch.float32),
            clipped=Bounded(low=0, high=1, shape=(a,), dtype=torch.bool),
            servo_residual_px=Unbounded(shape=(a,), dtype=torch.float32),
            shape=(),
        )
        if self.from_pixels:
            shape = (cfg.image_height, cfg.image_width, 3)
            obs["pixels"] = Bounded(low=0, high=255, shape=shape, dtype=torch.uint8)
        self.observation_spec = obs
        self.action_spec = Bounded(
            low=-cfg.max_step_px, high=cfg.max_step_px, shape=(a, 2), dtype=torch.float32
        )
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=()
        )

    def _set_seed(self, seed: int | None) -> None:
        """Nothing stochastic here: the robot and the camera are the randomness."""

    def _observe(self) -> None:
        if not self.camera.update(time.monotonic(), 2.0 * self.config.control_period):
            self._lost = True
            self.link.set_tracking(None, time.monotonic())
            log.warning("RavenEnv: tracking lost; the robot holds and the episode is truncated")

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "target_px" in tensordict.keys():  # noqa: SIM118 - TensorDict
            target = tensordict.get("target_px").detach().cpu().double().numpy()
            self._target = target.reshape(-1, 2)
        self._steps, self._lost = 0, False
        self._clipped[:] = False
        self._residual[:] = 0.0
        self._observe()
        if self.camera.result is None:
            raise RuntimeError(
                "RavenEnv.reset: no camera frame could be tracked; check the image topic and "
                "that every marker is visible"
            )
        return self._output(done=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().double().numpy().reshape(self.num_arms, 2)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"RavenEnv received a non-finite action: {action.tolist()}")
        bound = self.config.max_step_px
        bounded = np.clip(action, -bound, bound)
        wrist = self.camera.result.positions["robot"].astype(np.float64)
        desired = wrist + bounded
        if self._workspace is not None:
            clipped_px = np.clip(desired, self._workspace[:, 0], self._workspace[:, 1])
        else:
            clipped_px = desired
        self._clipped = np.any(clipped_px != desired, axis=-1) | np.any(bounded != action, axis=-1)
        result = self.servo.servo_to(clipped_px, self.config.control_period)
        self._lost = result.reason is not None
        self._observe()
        raw = np.asarray(self.camera.result.measured["robot"], dtype=np.float64)
        robot = np.where(np.isfinite(raw), raw, self.camera.result.positions["robot"])
        self._residual = np.linalg.norm(robot - clipped_px, axis=-1)
        log.debug(
            "RavenEnv: servo residual %s px after %d frames", result.residual_px, result.frames
        )
        self._steps += 1
        return self._output(done=True)

    def _output(self, done: bool) -> TensorDictBase:
        res = self.camera.result
        f32 = dict(dtype=torch.float32, device=self.device)
        tissue = torch.as_tensor(np.asarray(res.positions["tissue"]), **f32).reshape(-1, 2)
        target = torch.as_tensor(self._target, **f32)
        error = total_error(tissue, target).reshape(1)
        out = {
            "tissue_px": tissue,
            "robot_px": torch.as_tensor(np.asarray(res.positions["robot"]), **f32).reshape(-1, 2),
            "target_px": target,
            "error_px2": error,
            "clipped": torch.as_tensor(self._clipped, device=self.device),
            "servo_residual_px": torch.as_tensor(self._residual, **f32),
        }
        if self.from_pixels:
            out["pixels"] = torch.as_tensor(self.camera.frame.image, device=self.device)
        terminated = is_success(error, self.config.success_px2) & done
        truncated = torch.tensor([done and (self._steps >= self.config.max_steps or self._lost)])
        out["terminated"] = terminated.reshape(1)
        out["truncated"] = truncated.to(self.device)
        out["done"] = out["terminated"] | out["truncated"]
        if done:
            out["reward"] = -error
        return TensorDict(out, batch_size=(), device=self.device)
