"""The Raven robot: a backend of the task contract (:class:`tissuerl.envs.TaskEnv`), so models,
planners and demonstrations move between the simulation and the robot unchanged, in the image
(one camera, pixels) or in a stereo camera's frame (millimetres)."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from tissuerl.envs.contract import TaskEnv, TaskSpec
from tissuerl.envs.stereo_env import stereo_tracking_specs, stereo_view_specs
from tissuerl.hardware.control.faults import (
    FaultLimits,
    RavenCameraStale,
    RavenFault,
    RavenPedalTimeout,
    RavenTrackingLost,
    robot_fault,
)
from tissuerl.hardware.control.servo import ServoConfig, VisualServo
from tissuerl.hardware.env.tracked import StereoTrackedCamera, TrackedCamera

__all__ = [
    "RavenEnv",
    "RavenEnvConfig",
    "RavenTrackingLost",
    "StereoTrackedCamera",
    "TrackedCamera",
]

log = logging.getLogger(__name__)

# The robot's task settings are the contract's: counts, bound, period, thresholds, image size.
RavenEnvConfig = TaskSpec


class RavenEnv(TaskEnv):
    """Move marked tissue points onto image targets with the Raven, through the camera.

    ## Description
    The robot backend of the task contract (:class:`tissuerl.envs.TaskEnv`), with the specs,
    reward and episode end of :class:`tissuerl.envs.TissueEnv`. Each step servoes the wrists
    (:class:`~tissuerl.hardware.control.servo.VisualServo` over a connected
    :class:`~tissuerl.hardware.ros.link.RavenLink`) to their desired image positions within one
    control period, then observes the markers in the first camera frame taken after the move.

    ## Action Space
    ``action`` ``[A, 2]`` float32 pixels, ``Bounded`` to ``+-max_step_px``: desired image
    displacement of each wrist for one period; desired positions outside the link's image
    workspace square (the whole image without one) are clipped onto it (``clipped``).

    ## Observation Space
    ``tissue_px`` ``[P, 2]``, ``robot_px`` ``[A, 2]``, ``target_px`` ``[P, 2]``, ``error_px2``
    ``[1]``, ``clipped`` ``[A]`` bool, ``servo_residual_px`` ``[A]``, and the tracker's
    ``tissue_found`` ``[P]``, ``robot_found`` ``[A]``, ``tracking_ok`` ``[1]`` (the keys of
    ``TissueEnv(obs_source="vision")``); ``pixels`` ``[H, W, 3]`` uint8 with
    ``from_pixels=True``. Positions are the tracker's, pixels.

    ## Reward
    ``-total_error(tissue_px, target_px)``, px².

    ## Starting State
    Whatever the tissue is in: a robot cannot reset it. Reset re-reads the camera and sets the
    target: the input's ``target_px``, else the current one (the constructor's at first).
    :meth:`sample_target` draws a reachable one by driving the wrists (5 px inside their
    squares) and back.

    ## Episode End
    ``terminated`` below ``success_px2``; ``truncated`` after ``max_steps``.

    ## Faults
    ``step`` (also ``reset`` and the calibration) raises a
    :class:`~tissuerl.hardware.control.faults.RavenFault` instead of returning a stale observation,
    checked in this order: E-stop (:class:`~tissuerl.hardware.control.faults.RavenEStopped`), no
    robot state beyond ``fault_limits.state_stale_s``
    (:class:`~tissuerl.hardware.control.faults.RavenStateStale`), no camera frame beyond
    ``camera_stale_s`` (:class:`~tissuerl.hardware.control.faults.RavenCameraStale`), a marker lost
    beyond the tracker's bridge (:class:`~tissuerl.hardware.control.RavenTrackingLost`). The
    link holds the robot until then (zero increments) and nothing is left to send after it.
    Pedal up is a pause: the step waits (logged once), is carried out when the pedal is down
    again and counts once; after ``pause_timeout_s`` it raises
    :class:`~tissuerl.hardware.control.faults.RavenPedalTimeout`.

    ## In a stereo camera's frame
    A task whose ``config.frame`` is :data:`~tissuerl.frames.CAMERA` (the 3-D tissue) runs
    the same way in millimetres: ``camera`` gives stereo pairs
    (:class:`~tissuerl.hardware.ros.camera.RosStereoSource`), ``tracker`` is a
    :class:`~tissuerl.vision.StereoTracker`, the servo's Jacobians are ``[3, 3]`` mm per
    micron from x, y and z moves (:meth:`ServoConfig.for_camera_frame` by default), the
    link's ``workspace_px`` are 3-D boxes in mm (required), and the keys are those of
    :class:`~tissuerl.envs.stereo_env.StereoTissueEnv` with ``obs_source="vision"``
    (``tissue_mm``, ``robot_mm``, ``target_mm``, ``error_mm2``, ``servo_residual_mm``, the
    per-view pixels, ``pixels_right``). Sampled targets keep their wrists 3 mm inside the
    boxes.

    ## Arguments
    Args:
        link: a connected :class:`~tissuerl.hardware.ros.link.RavenLink`.
        camera: a frame source with ``read(after_s, timeout_s)`` (pairs in the camera frame).
        tracker: a marker tracker with ``track(image)`` and ``config`` (a ``StereoTracker``
            in the camera frame).
        target_px: default target, pixels ``[P, 2]`` (mm ``[P, 3]`` in the camera frame).
        config: task settings (:class:`~tissuerl.envs.TaskSpec`).
        servo_config: servo settings.
        from_pixels: also return the camera frame.
        calibrate: estimate the image Jacobians now (small moves of each arm).
        owned: parts this env frees in :meth:`close`, in order (e.g. the link, then the
            camera: the link's last message holds the robot).
        seed: seed of :meth:`sample_target`'s placements.
        device: torch device of the outputs.
        fault_limits: when a held robot stops the run, and the pause timeout of a pedal let
            go (:class:`~tissuerl.hardware.control.faults.FaultLimits`).

    Examples:
        >>> camera, tracker = RosImageSource(), MarkerTracker()  # doctest: +SKIP
        >>> env = RavenEnv(link, camera, tracker, target_px=target)  # doctest: +SKIP
        >>> td = env.rollout(10, planner)  # doctest: +SKIP
    """

    tracks_itself = True
    target_margin_px = 5.0

    def __init__(
        self,
        link: Any,
        camera: Any,
        tracker: Any,
        *,
        target_px: np.ndarray | None = None,
        config: TaskSpec | None = None,
        servo_config: ServoConfig | None = None,
        from_pixels: bool = False,
        calibrate: bool = True,
        owned: tuple[Any, ...] = (),
        seed: int | None = None,
        device: str | torch.device = "cpu",
        fault_limits: FaultLimits | None = None,
    ) -> None:
        self.config = config if config is not None else TaskSpec()
        stereo = TaskSpec.of(self.config).frame.dim == 3
        tracker_config = getattr(tracker, "config", None)
        if stereo:  # the per-view tracker's settings (colours, counts)
            tracker_config = getattr(tracker_config, "tracker", tracker_config)
        super().__init__(
            self.config,
            from_pixels=from_pixels,
            obs_source="vision",
            tracker_config=tracker_config,
            seed=seed,
            device=device,
        )
        self.stereo = stereo
        self._owned, self._closing = tuple(owned), False
        self.fault_limits = fault_limits if fault_limits is not None else FaultLimits()
        #: steps carried out on the robot since construction (a paused step counts once)
        self.steps_done = 0
        self.link = link
        self.camera = (StereoTrackedCamera if stereo else TrackedCamera)(camera, tracker)
        if stereo and servo_config is None:
            servo_config = ServoConfig.for_camera_frame()
        dim = self.frame.dim
        self.servo = VisualServo(link, self.camera, servo_config, num_arms=self.num_arms, dim=dim)
        ws = link.limits.workspace_px
        if ws is None and stereo:
            raise ValueError(
                "RavenEnv in a camera frame needs each wrist's box in mm: give the link "
                "SafetyLimits(workspace_px=((x_min, y_min, z_min), (x_max, y_max, z_max)) per arm)"
            )
        if stereo:
            self.target_margin_px = 3.0  # mm
        if ws is None:
            cfg = self.config
            ws = [[[0.0, 0.0], [cfg.image_width - 1.0, cfg.image_height - 1.0]]] * self.num_arms
        self._workspace = np.asarray(ws, dtype=np.float64)[None]
        if target_px is not None:
            self._targets[0] = np.asarray(target_px, dtype=np.float64).reshape(-1, 2)
        self._make_specs()
        if calibrate:
            self._calibrate()

    # -- faults: what stops the run, and the pause of a pedal let go -------------------------
    # The link holds the robot message by message (short limits, crossed routinely under
    # load); whether the run can go on is decided here, once per control period, because only
    # the env sees the robot's state, the camera and the tracker together.
    def _frame_age_s(self) -> float:
        """Seconds since the newest camera frame arrived (inf before the first)."""
        frame = self.camera.camera.read(-np.inf, 0.0)
        if frame is None:
            return np.inf
        return time.monotonic() - getattr(frame, "received_s", frame.captured_s)

    def _fault(self, *, tracking: bool = True) -> RavenFault | None:
        """The fault that stops the run now, or None (pedal up is a pause, not a fault)."""
        lim, state = self.fault_limits, self.link.state
        age = np.inf if state is None else time.monotonic() - state.received_s
        fault = robot_fault(None if state is None else int(state.runlevel), age, lim)
        if fault is None and not (frame_age := self._frame_age_s()) <= lim.camera_stale_s:
            fault = RavenCameraStale(
                f"no camera frame for {frame_age:.1f} s (limit {lim.camera_stale_s:.1f} s)"
            )
        res = self.camera.result
        if fault is None and tracking and res is not None and not res.tracking_ok:
            lost = [f"{c} {np.flatnonzero(f).tolist()}" for c, f in res.lost.items() if np.any(f)]
            bridge = self.tracker_config.max_misses
            detail = f"{', '.join(lost)} unseen beyond the tracker's bridge of {bridge} frames"
            fault = RavenTrackingLost(detail)
        return fault

    def _stop(self, fault: RavenFault) -> RavenFault:
        """Hold the robot for good (nothing left to send, no tracking) and return ``fault``.

        The fault's ``steps_done`` is this env's count of steps carried out before it.
        """
        # Without this, motion still pending would go out once the cause clears (a stale
        # state that comes back, the pedal pressed again) although nobody is driving.
        self.link.command(np.zeros((self.num_arms, 3)))
        self.link.set_tracking(None, time.monotonic())
        fault.steps_done = self.steps_done
        return fault

    def _wait_for_state(self) -> None:
        """While the link holds for a stale robot state, wait for it, up to the fault limit."""
        # A step must not return as done while the robot is silent (its motion was refused):
        # either the state comes back (a stalled loop, a loaded machine) or it is a fault.
        hold_s = self.link.limits.state_timeout_s
        while (state := self.link.state) is not None:
            age = time.monotonic() - state.received_s
            if not hold_s < age <= self.fault_limits.state_stale_s:
                return
            time.sleep(0.01)

    def _guard(self, *, pause: bool) -> None:
        """Raise the fault that stops the run; with ``pause``, wait while the pedal is up."""
        self._wait_for_state()
        fault = self._fault()
        if fault is not None:
            raise self._stop(fault)
        if pause and not self.link.engaged_since(time.monotonic()):
            self._pause()

    def _pause(self) -> None:
        """Wait for the pedal (nothing moves meanwhile); raise after the pause timeout."""
        lim, start = self.fault_limits, time.monotonic()
        log.warning(
            "RavenEnv: pedal up: paused, no action is taken or counted; press the pedal to "
            "continue (the run stops after %.0f s)",
            lim.pause_timeout_s,
        )
        while not self.link.engaged_since(time.monotonic()):
            fault = self._fault(tracking=False)  # frames are not tracked while paused
            waited = time.monotonic() - start
            if fault is None and waited > lim.pause_timeout_s:
                fault = RavenPedalTimeout(
                    f"pedal up for {waited:.0f} s (pause timeout {lim.pause_timeout_s:.0f} s)"
                )
            if fault is not None:
                raise self._stop(fault)
            time.sleep(0.05)  # the run level arrives at 1 kHz; 20 checks a second suffice
        log.warning("RavenEnv: pedal down after %.1f s: continuing", time.monotonic() - start)

    def _held_since(self, t_s: float) -> bool:
        """Whether the link refused motion for a stale state or frame after ``t_s`` (monotonic)."""
        passing = ("robot state stale", "tracking lost")
        events = getattr(self.link, "events", [])
        return any(e.end_s >= t_s and e.reason.startswith(passing) for e in events)

    def _calibrate(self, attempts: int = 5) -> None:
        """Estimate the image Jacobians; a pedal let go meanwhile pauses, then starts again.

        A calibration whose moves the link refused for a state or frame that stalled and came
        back (a loaded machine) is tried again, ``attempts`` times in all; any other failure
        raises at once.
        """
        failed = 0
        while True:
            self._guard(pause=True)
            start = time.monotonic()
            try:
                self.servo.calibrate()
                return
            except RuntimeError as exc:
                self._wait_for_state()
                fault = self._fault()
                if fault is not None:
                    raise self._stop(fault) from exc
                if self.link.engaged_since(start):
                    failed += 1
                    if failed >= attempts or not self._held_since(start):
                        raise
                    log.warning("RavenEnv: calibration failed (%s); calibrating again", exc)
                # else the pedal went up: the guard pauses, then the calibration starts again

    # -- the backend: the robot through its camera -------------------------------------------
    def _observe(self) -> bool:
        """Track the first frame taken from now on; False if none came or tracking is lost."""
        wait_s = max(2.0 * self.config.control_period, self.fault_limits.camera_stale_s)
        return self.camera.update(time.monotonic(), wait_s)

    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        self._observe()
        self._guard(pause=False)  # a reset moves nothing: the pedal may be up
        if self.camera.result is None:
            raise RuntimeError(
                "RavenEnv.reset: no camera frame could be tracked; check the image topic and "
                "that every marker is visible"
            )

    def _default_target(self, index: int) -> np.ndarray:
        # A robot keeps its target across resets: sampling a new one would move the arms.
        return self._targets[index]

    def _workspaces(self) -> np.ndarray:
        return self._workspace

    def _wrist_px(self) -> np.ndarray:
        if self.camera.result is None:
            self._observe()
        return self.camera.result.positions["robot"].astype(np.float64)[None]

    def _measured_wrist_px(self) -> np.ndarray:
        # The servo closes its loop on raw centroids; the filtered value fills a missed one.
        res = self.camera.result
        raw = np.asarray(res.measured["robot"], dtype=np.float64)
        return np.where(np.isfinite(raw), raw, res.positions["robot"])

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        while True:
            self._guard(pause=True)
            start = time.monotonic()
            result = self.servo.servo_to(desired_px[0], self.config.control_period)
            self._observe()
            if self.link.engaged_since(start):
                break
            # The pedal went up (or the robot stopped) during the period: what was sent was
            # discarded. The guard pauses or raises; the same desired pixels are servoed to
            # again after it, so the step is carried out once and counted once.
        self._guard(pause=False)
        self.steps_done += 1
        log.debug("RavenEnv: servo residual %s px, %d frames", result.residual_px, result.frames)
        return np.linalg.norm(self._measured_wrist_px() - desired_px[0], axis=-1)[None]

    def _make_specs(self) -> None:
        super()._make_specs()
        if self.stereo:  # the stereo keys of StereoTissueEnv(obs_source="vision")
            s = self.task_spec
            size = (s.image_height, s.image_width) if self.from_pixels else None
            obs = self.observation_spec
            obs.update(stereo_view_specs(self.batch_size, self.num_points, self.num_arms, size))
            self.observation_spec = obs

    def _tracking_specs(self):  # noqa: ANN202 - a Composite
        if self.stereo:
            return stereo_tracking_specs(self.batch_size, self.num_points, self.num_arms)
        return super()._tracking_specs()

    def stereo_calibration(self) -> Any:
        """The stereo camera's calibration the tracker triangulates with (camera frame only)."""
        if not self.stereo:
            raise AttributeError("RavenEnv.stereo_calibration: this task's camera is not stereo")
        return self.camera.tracker.calibration

    def render(self, index: int = 0, view: str = "left") -> np.ndarray:
        """The last tracked camera frame (``view``: ``"left"`` or ``"right"`` of a stereo
        pair), RGB uint8 ``[H, W, 3]``."""
        del index  # one robot
        frame = self.camera.frame
        if frame is None:
            raise RuntimeError("RavenEnv.render: no camera frame tracked yet; reset() first")
        if view not in ("left", "right") or (view == "right" and not self.stereo):
            raise ValueError(f"unknown view {view!r}: 'left' (or 'right' of a stereo camera)")
        return frame.right if view == "right" else frame.image

    def _read(self) -> dict[str, np.ndarray]:
        res = self.camera.result
        out = {"tracking_ok": np.array([[res.tracking_ok]])}
        if self.stereo:
            out.update(self.camera.observation())
        else:
            for c in self.tracker_config.classes:
                out[f"{c.name}_px"] = np.asarray(res.positions[c.name], dtype=np.float64)[None]
                out[f"{c.name}_found"] = np.asarray(res.found[c.name], dtype=bool)[None]
        if self.from_pixels:
            out["pixels"] = self.camera.frame.image[None]
            if self.stereo:
                out["pixels_right"] = self.camera.frame.right[None]
        return out

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        start = self._wrist_px()[0].copy()
        self.drive_to(wrist_px, during="sampling a target")
        tissue = np.asarray(self.camera.result.positions["tissue"], dtype=np.float64).copy()
        self.drive_to(start, during="sampling a target")
        return tissue

    # -- driving ---------------------------------------------------------------------------
    def drive_to(
        self,
        goal_px: np.ndarray,
        *,
        settle_steps: int = 3,
        during: str = "driving the wrists",
        max_steps: int = 40,
    ) -> None:
        """Step the wrists straight to ``goal_px`` (pixels ``[A, 2]``; mm ``[A, 3]`` in a
        camera frame), then hold still. The drive ends early when the wrists stop getting
        closer for three steps (something stops them: a support under the grasped tissue).

        Raises:
            RavenFault: a fault stopped the robot on the way (it holds).
        """
        goal_px = np.asarray(goal_px, dtype=np.float64)
        bound = self.task_spec.max_step_px
        arrive = 0.2 if self.stereo else 0.5  # mm, px
        best, stalled = np.inf, 0
        for _ in range(max_steps):
            wrist = self._wrist_px()[0]
            gap = np.abs(goal_px - wrist).max()
            if gap < arrive:
                break
            stalled = stalled + 1 if gap > best - 0.1 * arrive else 0
            best = min(best, gap)
            if stalled >= 3:
                log.info("RavenEnv: the wrists stopped %.2f short of the goal %s", gap, during)
                break
            self.checked_step(np.clip(goal_px - wrist, -bound, bound), during)
        for _ in range(settle_steps):
            self.checked_step(np.zeros_like(goal_px), during)

    def checked_step(self, action: np.ndarray, during: str) -> TensorDict:
        """One step of ``action`` (pixels ``[A, 2]``); ``during`` names it in the log.

        Raises:
            RavenFault: a fault stopped the robot (it holds).
        """
        td = TensorDict({"action": torch.as_tensor(action, dtype=torch.float32)}, batch_size=())
        try:
            return self.step(td)
        except RavenFault as fault:
            log.debug("RavenEnv: %s while %s", fault.cause, during)
            raise

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Stop the robot (the link's last message: zero increments), free what it owns."""
        if self._closing:
            return
        self._closing = True
        try:
            for part in self._owned:
                try:
                    part.close()
                except Exception as exc:  # noqa: BLE001 - free the rest whatever happens
                    log.warning("closing %s failed: %s", type(part).__name__, exc)
        finally:
            super().close(raise_if_closed=raise_if_closed)
