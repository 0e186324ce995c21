"""The scripted operator: how a human-like hand moves the wrists, and where demonstrations go.

One operator for every scripted demonstration, in simulation
(:class:`~tissuerl.demos.ScriptedDemonstrator`) and on the robot
(``tissuerl.hardware.env.record_ros_demos``): a preferred speed that drifts from step to step,
small hand tremor and random hesitations (:class:`ScriptedOperator`), and turning points spread
over the workspace so that a few demonstrations cover it (:func:`spread_goals`; the paper's
demonstrations "encompass a wide range of desired positions and workspaces").
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from tissuerl.envs import TissueTask

__all__ = ["ScriptedConfig", "ScriptedOperator", "spread_goals"]


@dataclasses.dataclass(frozen=True)
class ScriptedConfig:
    """How the scripted operator moves.

    Args:
        gain: Fraction of the damped least-squares step taken per period (before the speed
            limit).
        damping_px: Damping of the least-squares inverse, pixels.
        speed_px: ``(low, high)`` range of the operator's preferred wrist speed, pixels per
            period; the speed drifts inside it (uneven speed).
        speed_drift: Per-step change of the speed, as a fraction of the range (random walk).
        tremor_px: Standard deviation of the hand noise added to each move, pixels.
        hesitate_prob: Chance per step of starting a hesitation (both arms stop).
        hesitate_steps: ``(min, max)`` length of a hesitation, control periods.
        probe_px: Wrist offset of the finite-difference Jacobian, pixels.
        refresh_every: Re-estimate the Jacobian every this many steps (0: once per demo).
        stop_px2: Stop once the total error has stayed below this for ``hold_steps`` steps
            (None: the task's success threshold).
        hold_steps: Steps below ``stop_px2`` before stopping.
        min_steps: Never stop before this many steps (the operator keeps refining).
        max_steps: Stop after this many steps whatever the error.
    """

    gain: float = 0.3
    damping_px: float = 0.3
    speed_px: tuple[float, float] = (1.5, 4.5)
    speed_drift: float = 0.25
    tremor_px: float = 0.4
    hesitate_prob: float = 0.1
    hesitate_steps: tuple[int, int] = (1, 3)
    probe_px: float = 4.0
    refresh_every: int = 30
    stop_px2: float | None = None
    hold_steps: int = 3
    min_steps: int = 40
    max_steps: int = 120

    def __post_init__(self) -> None:
        if not 0 < self.gain <= 1:
            raise ValueError("ScriptedConfig.gain must be in (0, 1]")
        if not 0 < self.speed_px[0] <= self.speed_px[1]:
            raise ValueError("ScriptedConfig.speed_px must be (low, high) with 0 < low <= high")
        if not 0 <= self.hesitate_prob < 1:
            raise ValueError("ScriptedConfig.hesitate_prob must be in [0, 1)")
        if not 1 <= self.min_steps <= self.max_steps:
            raise ValueError("ScriptedConfig needs 1 <= min_steps <= max_steps")


class ScriptedOperator:
    """The human side of a scripted demonstration: a wanted wrist move made to look operated.

    Each :meth:`move` takes the move the operator wants and returns the one made: with
    probability ``hesitate_prob`` a hesitation starts (both arms stop for ``hesitate_steps``
    periods); otherwise the preferred speed drifts (a random walk inside ``speed_px``), each
    arm's move is shortened to that speed and hand tremor is added. The simulated demonstrator
    (:class:`ScriptedDemonstrator`) and the robot's (``tissuerl.hardware.env.record_ros_demos``)
    both move through it.

    Args:
        config: ``speed_px``, ``speed_drift``, ``tremor_px``, ``hesitate_prob`` and
            ``hesitate_steps`` are used.
        rng: the operator's randomness (shared with the caller's other draws, in call order).

    Examples:
        >>> operator = ScriptedOperator(ScriptedConfig(), np.random.default_rng(0))
        >>> operator.start()
        >>> operator.move(np.array([[10.0, 0.0], [0.0, 0.0]])).shape  # pixels per period
        (2, 2)
    """

    def __init__(self, config: ScriptedConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng
        self.speed = float(np.mean(config.speed_px))
        self.pause = 0

    def start(self) -> None:
        """Start a demonstration: a fresh preferred speed, no hesitation under way."""
        self.speed = self.rng.uniform(*self.config.speed_px)
        self.pause = 0

    def move(self, wanted_px: np.ndarray) -> np.ndarray:
        """The move made, pixels ``[A, 2]``, for the move ``wanted_px`` ``[A, 2]`` (pixels)."""
        s = self.config
        if self.pause == 0 and self.rng.random() < s.hesitate_prob:
            self.pause = int(self.rng.integers(s.hesitate_steps[0], s.hesitate_steps[1] + 1))
        if self.pause > 0:
            self.pause -= 1
            return np.zeros_like(wanted_px, dtype=np.float64)
        lo, hi = s.speed_px
        self.speed = float(
            np.clip(self.speed + self.rng.normal(0, s.speed_drift * (hi - lo)), lo, hi)
        )
        norm = np.linalg.norm(wanted_px, axis=1, keepdims=True)
        move = wanted_px * np.minimum(1.0, self.speed / np.maximum(norm, 1e-9))
        return move + self.rng.normal(0.0, s.tremor_px, move.shape)


def spread_goals(
    workspace_px: np.ndarray | TissueTask,
    num: int,
    rng: np.random.Generator,
    margin: float = 0.1,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Start and goal wrist placements spread over the workspace, one pair per demonstration.

    Demonstration ``i`` sends arm ``a`` towards the workspace border in direction
    ``2 pi (i + jitter) / num + a pi / 2`` and starts it from the opposite side, so that ``num``
    demonstrations sweep the arms across their squares in different directions and
    combinations (together, apart, crossing).

    Args:
        workspace_px: per-arm squares ``[A, 2, 2]`` (``(u_min, v_min), (u_max, v_max)``),
            pixels; or a task with ``workspace_px`` (a :class:`~tissuerl.envs.TissueTask`).
        num: demonstrations.
        rng: the draws (directions' jitter, reaches).
        margin: fraction of each square's half-size kept free at its border.

    Returns:
        ``num`` pairs of ``(start, goal)`` wrist pixels, each ``[A, 2]``.
    """
    ws = np.asarray(getattr(workspace_px, "workspace_px", workspace_px), dtype=np.float64)
    centre = ws.mean(axis=1)
    half = (ws[:, 1] - ws[:, 0]) / 2 * (1 - margin)
    out = []
    for i in range(num):
        base = 2 * np.pi * (i + rng.uniform(-0.25, 0.25)) / num
        pairs = []
        for a in range(len(ws)):
            angle = base + a * np.pi / 2
            d = np.array([np.cos(angle), np.sin(angle)])
            d = d / np.abs(d).max()  # onto the square's border
            reach_goal, reach_start = rng.uniform(0.7, 1.0), rng.uniform(0.5, 1.0)
            pairs.append(
                (centre[a] - reach_start * half[a] * d, centre[a] + reach_goal * half[a] * d)
            )
        start = np.stack([p[0] for p in pairs])
        goal = np.stack([p[1] for p in pairs])
        out.append((start, goal))
    return out
