"""Visual servoing of the robot wrists, in the image or in a stereo camera's frame.

Each arm's measured motion is modelled locally as ``d_meas = J d_um`` with a Jacobian ``J``
(``[D, 3]``: ``[2, 3]`` pixels per micron for wrists tracked in one image, ``[3, 3]``
millimetres per micron for wrists triangulated by a stereo camera) estimated from small
calibration moves along the robot's axes at start-up and refined online with Broyden's
rank-one update from the observed motion. The controller is proportional in the measured
frame, mapped to the robot with the damped pseudo-inverse of ``J``; the link splits each
update into messages under the per-message cap. Arguments named ``_px`` carry the measured
frame's unit (pixels, or mm in a camera frame), as throughout the library.

Why hand-written: no library in the design's dependency set provides an uncalibrated image
Jacobian servo; the linear algebra is three NumPy lines.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["ImageJacobian", "ServoConfig", "ServoResult", "VisualServo", "WristMeasure"]

#: ``measure(after_s, timeout_s) -> (wrist_px [A, D] or None, measured_s)``: the newest wrist
#: measurement taken after ``after_s`` (``time.monotonic()`` seconds), or None when tracking
#: is lost; ``measured_s`` is when it was taken (a camera's exposure, not the image's arrival),
#: so passing it back as ``after_s`` waits for the next measurement.
WristMeasure = Callable[[float, float], tuple[np.ndarray | None, float]]


class _Link(Protocol):  # the part of RavenLink the servo uses (keeps the servo testable)
    def positions_um(self) -> np.ndarray | None: ...
    def positions_at(self, t_s: float) -> np.ndarray | None: ...
    def set_tracking(self, wrist_px: np.ndarray | None, measured_s: float) -> None: ...
    def set_image_jacobian(self, px_per_um: np.ndarray) -> None: ...
    def sent_since_um(self, t_s: float) -> np.ndarray: ...
    def command(self, increment_um: np.ndarray) -> None: ...
    def wait_idle(self, timeout_s: float) -> bool: ...
    def start_period(self) -> None: ...


@dataclass(frozen=True)
class ServoConfig:
    """Visual servo settings.

    Pixel quantities are in the measured frame's unit: millimetres for wrists tracked in a
    stereo camera's frame (:meth:`for_camera_frame`).

    Args:
        gain: fraction of the measured error corrected per camera frame (0, 1].
        max_update_um: cap on one arm's commanded increment per camera frame, microns.
        tolerance_px: the servo stops early when every wrist is this close, pixels.
        calib_step_um: size of each calibration move along one robot axis, microns.
        calib_axes: robot axes moved during calibration (and used by the servo).
        calib_signs: directions of the calibration moves along each axis, each move undone
            after it: ``(1.0, -1.0)`` both ways; ``(1.0,)`` only towards +, for a robot
            whose grasped tissue lies on something that would stop a move the other way
            (the fit would then see half the motion).
        damping_px: damping of the pseudo-inverse, pixels (keeps steps bounded near a
            singular Jacobian).
        broyden_rate: weight of each online Jacobian update, [0, 1]; 0 disables refinement.
        min_motion_um: robot motions smaller than this do not refine the Jacobian, microns
            (tracking noise would dominate them).
        frame_timeout_s: how long to wait for a camera measurement, seconds.
        calib_lost_s: how long calibration waits for a frame with the wrists tracked before
            it fails, seconds (as long as a run waits before it calls the camera stopped,
            ``FaultLimits.camera_stale_s``).
    """

    gain: float = 0.6
    max_update_um: float = 2_000.0
    tolerance_px: float = 0.5
    calib_step_um: float = 1_000.0
    calib_axes: tuple[int, ...] = (0, 1, 2)
    calib_signs: tuple[float, ...] = (1.0, -1.0)
    damping_px: float = 0.05
    broyden_rate: float = 0.1
    min_motion_um: float = 100.0
    frame_timeout_s: float = 0.5
    calib_lost_s: float = 2.0

    def __post_init__(self) -> None:
        if not self.calib_signs or any(abs(x) != 1.0 for x in self.calib_signs):
            raise ValueError(
                f"ServoConfig.calib_signs must be a non-empty tuple of 1.0 and -1.0, got "
                f"{self.calib_signs}"
            )

    @classmethod
    def for_camera_frame(cls, **overrides: float) -> ServoConfig:
        """Settings for wrists triangulated in millimetres (a stereo camera's frame).

        Stops within 0.1 mm; 2 mm calibration moves (triangulated depth is noisier than a
        pixel: 0.1-0.2 mm against 0.05 px), in + only (a robot whose +z lifts the grasped
        tissue off its support: the fake Raven's 3-D world); online refinement only from
        moves of 0.5 mm or more, above the depth noise.

        Examples:
            >>> ServoConfig.for_camera_frame().tolerance_px  # mm
            0.1
        """
        base = {
            "tolerance_px": 0.1,
            "calib_step_um": 2_000.0,
            "calib_signs": (1.0,),
            "damping_px": 0.01,
            "min_motion_um": 500.0,
        }
        return cls(**{**base, **overrides})


@dataclass(frozen=True)
class ServoResult:
    """Outcome of one servo period.

    Attributes:
        residual_px: per-arm distance between desired and last measured wrist, pixels ``[A]``
            (NaN where tracking was lost); mm in a camera frame.
        wrist_px: last measured wrist positions, pixels ``[A, D]`` (NaN when lost).
        frames: camera measurements used.
        reason: why the servo stopped early (``"tracking lost"``), or None.
    """

    residual_px: np.ndarray
    wrist_px: np.ndarray
    frames: int
    reason: str | None = None


class ImageJacobian:
    """Per-arm Jacobians ``[A, D, 3]`` of the measured wrist positions, per micron.

    ``D = 2`` (the default): pixels per micron, wrists tracked in one image; ``D = 3``:
    millimetres per micron, wrists triangulated in a stereo camera's frame.

    Args:
        num_arms: number of arms ``A``.
        axes: robot axes in use; the columns of the others stay zero.
        dim: coordinates ``D`` of a measured wrist position.

    Examples:
        >>> import numpy as np
        >>> jac = ImageJacobian(num_arms=1, axes=(0, 1))
        >>> jac.fit(0, np.array([[100.0, 0, 0], [0, 100, 0]]), np.array([[1.0, 0], [0, -1]]))
        >>> jac.matrix[0].round(3).tolist()
        [[0.01, 0.0, 0.0], [0.0, -0.01, 0.0]]
        >>> stereo = ImageJacobian(num_arms=1, dim=3)  # mm per micron
        >>> stereo.fit(0, np.eye(3) * 1000.0, np.diag([1.0, -1.0, -1.0]))
        >>> stereo.solve(0, np.array([0.0, 0.0, -2.0]), damping_px=0.0).round(6).tolist()
        [0.0, 0.0, 2000.0]
    """

    def __init__(self, num_arms: int = 2, axes: tuple[int, ...] = (0, 1, 2), dim: int = 2) -> None:
        if dim < 1:
            raise ValueError(f"ImageJacobian.dim must be >= 1, got {dim}")
        self.num_arms = num_arms
        self.axes = tuple(axes)
        self.dim = dim
        self.matrix = np.zeros((num_arms, dim, 3))
        self.calibrated = np.zeros(num_arms, dtype=bool)

    def fit(self, arm: int, moves_um: np.ndarray, shifts_px: np.ndarray) -> None:
        """Least-squares estimate from robot moves ``[K, 3]`` and the measured shifts ``[K, D]``."""
        ax = list(self.axes)
        sol, *_ = np.linalg.lstsq(np.asarray(moves_um)[:, ax], np.asarray(shifts_px), rcond=None)
        self.matrix[arm] = 0.0
        self.matrix[arm][:, ax] = sol.T
        self.calibrated[arm] = True

    def refine(self, arm: int, move_um: np.ndarray, shift_px: np.ndarray, rate: float) -> None:
        """Broyden's rank-one update from one observed move (microns) and shift ``[D]``."""
        d = np.zeros(3)
        d[list(self.axes)] = np.asarray(move_um)[list(self.axes)]
        dd = float(d @ d)
        if dd == 0.0 or not np.all(np.isfinite(shift_px)):
            return
        err = np.asarray(shift_px) - self.matrix[arm] @ d
        self.matrix[arm] += rate * np.outer(err, d) / dd

    def solve(self, arm: int, shift_px: np.ndarray, damping_px: float) -> np.ndarray:
        """Robot move (microns ``[3]``) giving ``shift_px`` ``[D]``: damped least squares."""
        jac = self.matrix[arm]
        # scale the damping to the Jacobian's size so it is expressed in the measured unit
        lam = (damping_px * np.linalg.norm(jac)) ** 2
        return jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(self.dim), np.asarray(shift_px))


class VisualServo:
    """Moves each wrist to its desired measured position within a control period.

    The measured position is a wrist's pixels in one image (``dim=2``) or its millimetres in
    a stereo camera's frame (``dim=3``, with :meth:`ServoConfig.for_camera_frame`); the
    Jacobian is calibrated from moves along the robot's axes either way.

    Args:
        link: a connected :class:`~tissuerl.hardware.ros.RavenLink` (or anything with its
            ``positions_um``/``set_tracking``/``set_image_jacobian``/``command``/``wait_idle``/
            ``start_period`` methods).
        measure: returns tracked wrist pixels after a given time (see :data:`WristMeasure`).
        config: servo settings.
        num_arms: number of arms ``A``.
        dim: coordinates ``D`` of a measured wrist position (2: pixels, 3: mm).

    Examples:
        >>> servo = VisualServo(link, measure)  # doctest: +SKIP
        >>> servo.calibrate()  # doctest: +SKIP
        >>> result = servo.servo_to(desired_px, period_s=0.5)  # doctest: +SKIP
        >>> result.residual_px  # doctest: +SKIP
    """

    def __init__(
        self,
        link: _Link,
        measure: WristMeasure,
        config: ServoConfig | None = None,
        *,
        num_arms: int = 2,
        dim: int = 2,
    ) -> None:
        self.link = link
        self.measure = measure
        self.config = config or ServoConfig()
        self.num_arms = num_arms
        self.dim = dim
        self.jacobian = ImageJacobian(num_arms, self.config.calib_axes, dim)
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # (wrist_px, pos_um)
        self._measured_s = -np.inf  # when the last measurement was taken (monotonic s)

    def _observe(self, after_s: float) -> np.ndarray | None:
        return self._observe_at(after_s)[0]

    def _observe_at(self, after_s: float) -> tuple[np.ndarray | None, float]:
        px, measured_s = self.measure(after_s, self.config.frame_timeout_s)
        self._measured_s = measured_s
        self.link.set_tracking(px, measured_s)
        return (None if px is None else np.asarray(px, dtype=np.float64)), measured_s

    def _move_and_measure(self, increment_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move by ``increment_um`` closed-loop on ``/ravenstate`` (the robot's queue-1
        subscriber drops messages that arrive in bursts), then measure the wrists."""
        before = self._require(self.link.positions_um(), "robot state")
        target = before + np.trunc(increment_um)
        for _ in range(5):
            self.link.start_period()  # each calibration move gets its own per-period budget
            self._observe(self._measured_s)  # keep tracking fresh, or the link holds
            remaining = target - self._settled_position()
            if np.all(np.abs(remaining) < 2.0):
                break
            self.link.command(remaining)
            if not self._wait_idle_tracking(2.0):
                break
        moved = self._settled_position() - before
        if np.any(np.abs(moved - np.trunc(increment_um)) > 0.25 * np.abs(increment_um).max()):
            raise RuntimeError(
                f"calibration move of {np.abs(increment_um).max():.0f} um was not carried out "
                f"(moved {np.round(moved).tolist()} um): {self._why_not()}"
            )
        return self._measure_now(), moved

    def _measure_now(self) -> np.ndarray:
        """The wrists in a frame taken from now on. Frames that time out (on a loaded machine
        one can come later than ``frame_timeout_s``) or do not track the wrists are waited
        past for up to ``calib_lost_s``; then tracking counts as lost."""
        after = time.monotonic()
        deadline = after + self.config.calib_lost_s
        while True:
            px, measured_s = self._observe_at(after)
            if px is not None:
                return px
            if time.monotonic() >= deadline:
                return self._require(None, "wrist tracking")
            after = max(after, measured_s)  # past a frame that came without the wrists

    def _wait_idle_tracking(self, timeout_s: float) -> bool:
        """Wait until the link has sent everything, measuring every camera frame meanwhile:
        tracking older than the safety limit (0.25 s) makes the link hold, and on a loaded
        machine sending one calibration move can take longer than that. False on timeout."""
        deadline = time.monotonic() + timeout_s
        while not self.link.wait_idle(0.0):
            if time.monotonic() >= deadline:
                return False
            self._observe(self._measured_s)  # waits for the next frame
        return True

    def _settled_position(self, quiet_s: float = 0.06, timeout_s: float = 1.0) -> np.ndarray:
        """Robot position once it has not changed for ``quiet_s`` (commands may be in flight)."""
        pos = self._require(self.link.positions_um(), "robot state")
        since, deadline = time.monotonic(), time.monotonic() + timeout_s
        while time.monotonic() - since < quiet_s and time.monotonic() < deadline:
            self._observe(self._measured_s)  # waits for the next frame; keeps tracking fresh
            now = self._require(self.link.positions_um(), "robot state")
            if np.any(now != pos):
                pos, since = now, time.monotonic()
        return pos

    def _why_not(self) -> str:
        hold = getattr(self.link, "hold_reason", lambda: None)()
        events = getattr(self.link, "events", [])
        if hold:
            return hold
        return events[-1].reason if events else "the robot did not follow (is it in PEDAL_DN?)"

    @staticmethod
    def _require(value: np.ndarray | None, what: str) -> np.ndarray:
        if value is None:
            raise RuntimeError(f"visual servo calibration needs {what}, which is unavailable")
        return value

    def calibrate(self) -> np.ndarray:
        """Estimate each arm's Jacobian from ``calib_step_um`` moves on each axis, in each of
        ``calib_signs``.

        Both arms move together (each arm's image motion depends only on its own move); every
        move is undone. Robot motion is taken from ``/ravenstate``, not from what was sent.

        Returns:
            The Jacobians, measured unit per micron ``[A, D, 3]``.

        Raises:
            RuntimeError: when tracking, robot state or motion is unavailable.
        """
        cfg = self.config
        px0 = self._measure_now()
        moves = [[] for _ in range(self.num_arms)]
        shifts = [[] for _ in range(self.num_arms)]
        for axis in cfg.calib_axes:
            for sign in cfg.calib_signs:
                inc = np.zeros((self.num_arms, 3))
                inc[:, axis] = sign * cfg.calib_step_um
                px1, moved = self._move_and_measure(inc)
                px2, back = self._move_and_measure(-inc)
                for arm in range(self.num_arms):
                    moves[arm] += [moved[arm], back[arm]]
                    shifts[arm] += [px1[arm] - px0[arm], px2[arm] - px1[arm]]
                px0 = px2
        for arm in range(self.num_arms):
            self.jacobian.fit(arm, np.array(moves[arm]), np.array(shifts[arm]))
        self.link.set_image_jacobian(self.jacobian.matrix)
        self._last = None
        return self.jacobian.matrix.copy()

    def increment_for(self, wrist_px: np.ndarray, desired_px: np.ndarray) -> np.ndarray:
        """Proportional robot increment (microns ``[A, 3]``) towards ``desired_px`` (pixels)."""
        cfg = self.config
        inc = np.zeros((self.num_arms, 3))
        for arm in range(self.num_arms):
            step = self.jacobian.solve(
                arm, cfg.gain * (desired_px[arm] - wrist_px[arm]), cfg.damping_px
            )
            norm = float(np.linalg.norm(step))
            inc[arm] = step if norm <= cfg.max_update_um else step * (cfg.max_update_um / norm)
        return inc

    def _refine(self, wrist_px: np.ndarray, measured_s: float) -> None:
        pos = self.link.positions_at(measured_s)  # the position the image shows
        if pos is None:
            return
        if self._last is not None and self.config.broyden_rate > 0:
            last_px, last_pos = self._last
            for arm in range(self.num_arms):
                move = pos[arm] - last_pos[arm]
                if np.linalg.norm(move) >= self.config.min_motion_um:
                    self.jacobian.refine(
                        arm, move, wrist_px[arm] - last_px[arm], self.config.broyden_rate
                    )
            # the link's image-space safety check keeps the calibrated Jacobian: an image
            # paired with a slightly later robot pose biases the online estimate
        self._last = (wrist_px.copy(), pos.copy())

    def servo_to(self, desired_px: np.ndarray, period_s: float) -> ServoResult:
        """Servo the wrists to ``desired_px`` (``[A, D]``) for at most ``period_s`` seconds.

        Returns:
            The residual per arm and the last measurement. When tracking is lost the robot is
            told to hold (the link's safety check refuses motion) and the servo returns.
        """
        if not self.jacobian.calibrated.all():
            raise RuntimeError("call calibrate() before servo_to()")
        desired = np.asarray(desired_px, dtype=np.float64)
        self.link.start_period()
        deadline = time.monotonic() + period_s
        frames, after = 0, self._measured_s  # the newest frame is as good as one from now
        wrist = np.full((self.num_arms, self.dim), np.nan)
        reason = None
        while time.monotonic() < deadline:
            px, measured_s = self._observe_at(after)
            after = measured_s  # the next frame, however late it arrives
            if px is None:
                self.link.command(np.zeros((self.num_arms, 3)))
                wrist, reason = np.full((self.num_arms, self.dim), np.nan), "tracking lost"
                break
            frames += 1
            wrist = px
            self._refine(px, measured_s)
            # Smith-predictor style: count motion already sent but not yet in the image, so
            # camera and command latency do not make the proportional loop overshoot.
            ahead = np.einsum(
                "aij,aj->ai", self.jacobian.matrix, self.link.sent_since_um(measured_s)
            )
            predicted = px + ahead
            if np.all(np.linalg.norm(desired - predicted, axis=1) <= self.config.tolerance_px):
                self.link.command(np.zeros((self.num_arms, 3)))
                break
            self.link.command(self.increment_for(predicted, desired))
        self.link.wait_idle(0.1)  # let the last update finish: the period ends at rest
        return ServoResult(
            residual_px=np.linalg.norm(desired - wrist, axis=1),
            wrist_px=wrist,
            frames=frames,
            reason=reason,
        )
