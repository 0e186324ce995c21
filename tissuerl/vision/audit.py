"""What vision lost, against the simulator's ground truth: hidden markers and swapped labels.

A tracker that loses a marker under an instrument bridges it with its filter's prediction;
when the marker reappears next to another one, the assignment may hand it the other's label
(a *swap*), and from then on the planner steers the wrong point. In simulation both are
countable: the env knows where every marker really is (``TissueEnv.true_tissue_px()``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from tensordict import TensorDictBase

__all__ = ["TrackingAudit", "swapped_labels"]


def swapped_labels(tracked_px: np.ndarray, true_px: np.ndarray) -> np.ndarray:
    """Which labels are on the wrong marker: label ``p``'s tracked position lies nearer
    another marker's true position than marker ``p``'s own.

    Args:
        tracked_px: ``[..., P, 2]`` what the tracker reports per label, pixels.
        true_px: ``[..., P, 2]`` where each marker really is, pixels.

    Returns:
        ``[..., P]`` bool.

    Examples:
        >>> true = np.array([[0.0, 0.0], [10.0, 0.0]])
        >>> swapped_labels(true[::-1], true).tolist(), swapped_labels(true + 4, true).tolist()
        ([True, True], [False, False])
    """
    tracked, true = np.asarray(tracked_px, np.float64), np.asarray(true_px, np.float64)
    if tracked.shape != true.shape or tracked.shape[-1:] != (2,):
        raise ValueError(
            f"tracked_px and true_px must both be [..., P, 2], got {tracked.shape} and {true.shape}"
        )
    dist = np.linalg.norm(tracked[..., :, None, :] - true[..., None, :, :], axis=-1)
    own = np.diagonal(dist, axis1=-2, axis2=-1)
    return dist.min(axis=-1) < own


class TrackingAudit:
    """Counts, over the observations of one episode, what vision hid, got wrong and swapped.

    Call it with each observation (``control(..., watch=audit)``); it reads ``tissue_px``
    (tracked) and ``tissue_found``, and asks ``true_px()`` for the ground truth; over a batch
    of envs, a frame counts as swapped where any env's labels are.

    Args:
        true_px: returns the markers' true positions now, ``[*B, P, 2]`` pixels
            (``env.true_tissue_px``).

    Attributes:
        frames: observations seen.
        hidden: marker-frames where a marker was not detected (summed over markers).
        swapped: frames where any label was on the wrong marker (:func:`swapped_labels`).
        worst_px: the largest distance of a tracked position from its true one, pixels.
    """

    def __init__(self, true_px: Callable[[], np.ndarray]) -> None:
        self.true_px = true_px
        self.frames = self.hidden = self.swapped = 0
        self.worst_px = 0.0

    def __call__(self, observation: TensorDictBase) -> None:
        found = observation.get("tissue_found").detach().cpu().numpy()
        p = found.shape[-1]  # a batch of envs: each env's labels against its own markers
        tracked = observation.get("tissue_px").detach().cpu().numpy().reshape(-1, p, 2)
        true = np.asarray(self.true_px()).reshape(-1, p, 2)
        self.frames += 1
        self.hidden += int((~found).sum())
        self.swapped += int(swapped_labels(tracked, true).any())
        self.worst_px = max(self.worst_px, float(np.linalg.norm(tracked - true, axis=-1).max()))

    def summary(self) -> dict:
        """``{"frames", "hidden", "swapped", "worst_px"}`` as plain numbers."""
        return {
            "frames": self.frames,
            "hidden": self.hidden,
            "swapped": self.swapped,
            "worst_px": round(self.worst_px, 3),
        }
