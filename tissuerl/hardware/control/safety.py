"""Safety checks applied to every increment before it is sent to the robot.

Pure NumPy: no ROS. :class:`SafetyMonitor.check` takes the increment the client wants to send and
what is known about the robot and the camera at that moment, and returns the increment that may be
sent (possibly reduced, or zero to hold) with the reason when it differs from the request.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["RunLevel", "SafetyInputs", "SafetyLimits", "SafetyMonitor", "max_fraction_inside"]

Box = tuple[tuple[float, ...], tuple[float, ...]]


class RunLevel(enum.IntEnum):
    """``raven_state.runlevel``, set by the robot's PLC. Increments apply only in PEDAL_DN.

    Defined here, beside the checks that use it, so that control needs nothing from the ROS
    layer; :mod:`tissuerl.hardware.ros.messages` re-exports it with the message classes.
    """

    E_STOP = 0
    INIT = 1
    PEDAL_UP = 2
    PEDAL_DN = 3


@dataclass(frozen=True)
class SafetyLimits:
    """Limits a robot client must respect.

    Args:
        workspace_px: per arm ``((u_min, v_min), (u_max, v_max))``, pixels: the image square each
            wrist must stay in (the paper's occlusion guard). For wrists tracked in a stereo
            camera's frame, per arm ``((x_min, y_min, z_min), (x_max, y_max, z_max))`` mm: the
            box each wrist must stay in, checked the same way with a ``[A, 3, 3]`` Jacobian
            (mm per micron). None disables the check.
        robot_box_um: per arm ``((x_min, y_min, z_min), (x_max, y_max, z_max))``, microns, in
            the arm's base frame. None disables the robot-space check.
        max_step_um: largest Euclidean increment of one arm in one message, microns (public
            Raven clients use about 180 at 1 kHz).
        max_period_um: largest summed increment magnitude of one arm in one control period,
            microns.
        state_timeout_s: robot state older than this is stale: hold, seconds.
        tracking_timeout_s: wrist tracking older than this is lost: hold, seconds.
        require_tracking: hold when no wrist tracking is available. Disable only for moves that
            do not need the camera (for example a dry run that moves nothing).
        margin_px: predicted wrists are kept this far inside ``workspace_px``, pixels. The
            prediction (last frame plus the image Jacobian times what was sent since) misses
            messages still in flight when the frame was taken (about 1.4 px each at 180 um and
            125 um per pixel), the Jacobian's error and tracking noise; the margin absorbs them.
            In mm with boxes in mm (0.5 is about three messages at 180 um, plus depth noise).

    Examples:
        >>> limits = SafetyLimits(robot_box_um=(((-5e4,) * 3, (5e4,) * 3),) * 2)
        >>> limits.max_step_um
        180.0
    """

    workspace_px: Sequence[Box] | None = None
    robot_box_um: Sequence[Box] | None = None
    max_step_um: float = 180.0
    max_period_um: float = 20_000.0
    state_timeout_s: float = 0.05
    tracking_timeout_s: float = 0.25
    require_tracking: bool = True
    margin_px: float = 3.0

    def __post_init__(self) -> None:
        if self.max_step_um <= 0 or self.max_period_um <= 0:
            raise ValueError("max_step_um and max_period_um must be positive")
        for name in ("workspace_px", "robot_box_um"):
            boxes = getattr(self, name)
            if boxes is None:
                continue
            for lo, hi in boxes:
                if np.any(np.asarray(lo) >= np.asarray(hi)):
                    raise ValueError(f"{name}: each box needs min < max, got {lo} and {hi}")


@dataclass(frozen=True)
class SafetyInputs:
    """What the client knows when it is about to send an increment.

    Attributes:
        runlevel: the robot's last reported run level, or None before the first state.
        state_age_s: seconds since the last ``/ravenstate`` arrived (inf before the first).
        pos_um: last reported wrist positions, microns ``[A, 3]``, or None.
        wrist_px: last tracked wrist positions, pixels ``[A, 2]`` (mm ``[A, 3]`` in a camera
            frame), or None when tracking is lost.
        tracking_age_s: seconds since ``wrist_px`` was measured.
        moved_since_track_um: increments sent since ``wrist_px`` was measured, microns ``[A, 3]``.
        robot_moved_since_track_um: the same displacement as the robot reports it (reported
            position now minus at the frame, plus what was sent since the last report), microns
            ``[A, 3]``. The image check keeps both predictions inside the square: the first
            misses commands that the robot applied late (a stalled loop, latency), the second
            commands still in flight.
        px_per_um: image Jacobian per arm, pixels per micron ``[A, 2, 3]`` (mm per micron
            ``[A, 3, 3]`` in a camera frame), or None when unknown.
    """

    runlevel: int | None
    state_age_s: float
    pos_um: np.ndarray | None
    wrist_px: np.ndarray | None = None
    tracking_age_s: float = float("inf")
    moved_since_track_um: np.ndarray | None = None
    robot_moved_since_track_um: np.ndarray | None = None
    px_per_um: np.ndarray | None = None


def max_fraction_inside(p: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest ``s`` in [0, 1] with ``p + s d`` inside ``[lo, hi]`` on every coordinate.

    A coordinate already outside may move back inward (no limit) but not further out (``s = 0``).
    """
    s = 1.0
    for pc, dc, lc, hc in zip(p, d, lo, hi, strict=True):
        if dc > 0:
            s = 0.0 if pc >= hc else min(s, (hc - pc) / dc)
        elif dc < 0:
            s = 0.0 if pc <= lc else min(s, (lc - pc) / dc)
    return float(max(0.0, min(1.0, s)))


class SafetyMonitor:
    """Checks each outgoing increment against :class:`SafetyLimits`.

    Hold conditions (the whole increment becomes zero): a NaN anywhere, no state or stale state,
    run level other than PEDAL_DN, tracking lost. Limiting conditions (an arm's increment is scaled
    down along its direction): the per-message cap, the per-period budget, the robot box, the image
    square (predicted with the image Jacobian).

    Args:
        limits: the limits.
        num_arms: number of arms ``A``.

    Examples:
        >>> import numpy as np
        >>> monitor = SafetyMonitor(SafetyLimits(require_tracking=False))
        >>> inputs = SafetyInputs(runlevel=3, state_age_s=0.001, pos_um=np.zeros((2, 3)))
        >>> allowed, reason = monitor.check(np.array([[300.0, 0, 0], [0, 0, 0]]), inputs)
        >>> float(allowed[0, 0]), reason
        (180.0, 'arm 0: 300 um per message capped to 180 um')
    """

    def __init__(self, limits: SafetyLimits, num_arms: int = 2) -> None:
        self.limits = limits
        self.num_arms = num_arms
        self._boxes_px = self._as_boxes(limits.workspace_px, (2, 3))
        self._boxes_um = self._as_boxes(limits.robot_box_um, (3,))
        self._period_um = np.zeros(num_arms)

    def _as_boxes(self, boxes: Sequence[Box] | None, dims: tuple[int, ...]) -> np.ndarray | None:
        if boxes is None:
            return None
        arr = np.asarray(boxes, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[:2] != (self.num_arms, 2) or arr.shape[2] not in dims:
            shapes = " or ".join(f"(2, {d})" for d in dims)
            raise ValueError(f"expected {self.num_arms} boxes of shape {shapes}, got {arr.shape}")
        return arr

    def start_period(self) -> None:
        """Start a new control period: the per-period budget is full again."""
        self._period_um[:] = 0.0

    @property
    def period_used_um(self) -> np.ndarray:
        """Summed increment magnitude per arm in the current period, microns ``[A]``."""
        return self._period_um.copy()

    def hold_reason(self, inputs: SafetyInputs) -> str | None:
        """Why no motion may be sent now, or None when motion is allowed."""
        lim = self.limits
        if inputs.runlevel is None or inputs.pos_um is None:
            return "no robot state received yet"
        if not np.isfinite(inputs.state_age_s) or inputs.state_age_s > lim.state_timeout_s:
            return (
                f"robot state stale: last /ravenstate {inputs.state_age_s * 1e3:.0f} ms ago "
                f"(limit {lim.state_timeout_s * 1e3:.0f} ms)"
            )
        if inputs.runlevel != RunLevel.PEDAL_DN:
            try:
                name = RunLevel(inputs.runlevel).name
            except ValueError:
                name = str(inputs.runlevel)
            return f"run level {name}: motion only in PEDAL_DN"
        if not np.all(np.isfinite(inputs.pos_um)):
            return "NaN in robot position"
        if inputs.wrist_px is None:
            return "tracking lost: no wrist position" if lim.require_tracking else None
        if not np.all(np.isfinite(inputs.wrist_px)):
            return "tracking lost: NaN wrist position"
        if inputs.tracking_age_s > lim.tracking_timeout_s:
            return (
                f"tracking lost: last wrist position {inputs.tracking_age_s * 1e3:.0f} ms old "
                f"(limit {lim.tracking_timeout_s * 1e3:.0f} ms)"
            )
        return None

    def check(
        self, increment_um: np.ndarray, inputs: SafetyInputs
    ) -> tuple[np.ndarray, str | None]:
        """Return the increment that may be sent and why it differs from the request.

        Args:
            increment_um: requested per-arm increment, microns ``[A, 3]``.
            inputs: the current robot and tracking state.

        Returns:
            ``(allowed, reason)``: ``allowed`` has the shape of ``increment_um``; ``reason`` is
            None when nothing was changed. The allowed increment is counted against the period's
            budget.
        """
        inc = np.asarray(increment_um, dtype=np.float64).reshape(self.num_arms, 3)
        zero = np.zeros_like(inc)
        if not np.all(np.isfinite(inc)):
            return zero, "NaN in commanded increment"
        hold = self.hold_reason(inputs)
        if hold is not None:
            return zero, hold
        allowed = inc.copy()
        reasons: list[str] = []
        for arm in range(self.num_arms):
            scale, why = self._arm_scale(arm, allowed[arm], inputs)
            if scale < 1.0:
                allowed[arm] *= scale
                reasons.append(f"arm {arm}: {why}")
        self._period_um += np.linalg.norm(allowed, axis=1)
        return allowed, ("; ".join(reasons) if reasons else None)

    def _arm_scale(self, arm: int, d: np.ndarray, inputs: SafetyInputs) -> tuple[float, str]:
        lim = self.limits
        norm = float(np.linalg.norm(d))
        if norm == 0.0:
            return 1.0, ""
        scale, why = 1.0, ""
        if norm > lim.max_step_um:
            scale = lim.max_step_um / norm
            why = f"{norm:.0f} um per message capped to {lim.max_step_um:.0f} um"
        left = max(0.0, lim.max_period_um - self._period_um[arm])
        if norm * scale > left:
            scale = left / norm
            why = f"per-period budget of {lim.max_period_um:.0f} um used up"
        if self._boxes_um is not None:
            assert inputs.pos_um is not None  # hold_reason guarantees it
            lo, hi = self._boxes_um[arm]
            s = max_fraction_inside(inputs.pos_um[arm], d * scale, lo, hi)
            if s < 1.0:
                scale *= s
                why = "robot box limit"
        if self._boxes_px is not None and inputs.wrist_px is not None:
            s, why_px = self._image_fraction(arm, d * scale, inputs)
            if s < 1.0:
                scale *= s
                why = why_px
        return scale, why

    def _image_fraction(self, arm: int, d: np.ndarray, inputs: SafetyInputs) -> tuple[float, str]:
        assert self._boxes_px is not None and inputs.wrist_px is not None
        lo, hi = self._boxes_px[arm] + np.array([[1.0], [-1.0]]) * self.limits.margin_px
        px = np.asarray(inputs.wrist_px[arm], dtype=np.float64)
        if inputs.px_per_um is None:
            # Without a Jacobian the direction in the image is unknown: move only from inside.
            inside = bool(np.all(px >= lo) and np.all(px <= hi))
            return (1.0, "") if inside else (0.0, "outside image workspace, no image Jacobian")
        jac = np.asarray(inputs.px_per_um[arm], dtype=np.float64)
        if jac.shape[0] != len(px) or len(px) != len(lo):
            raise ValueError(
                f"arm {arm}: the workspace has {len(lo)} coordinates, the wrist {len(px)} and "
                f"the Jacobian {jac.shape[0]} rows: track, calibrate and bound the wrists in one "
                "frame (pixels, or mm in a camera frame)"
            )
        moved = [
            np.asarray(m[arm], dtype=np.float64)
            for m in (inputs.moved_since_track_um, inputs.robot_moved_since_track_um)
            if m is not None
        ] or [np.zeros(3)]
        s = min(max_fraction_inside(px + jac @ m, jac @ d, lo, hi) for m in moved)
        return s, "image workspace limit"
