"""Constant-velocity Kalman filters (filterpy) for image-space marker tracks."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tissuerl.vision.config import KalmanConfig

__all__ = ["PointFilter"]


def _inv2x2(m: np.ndarray) -> np.ndarray:
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    det = a * d - b * c
    return np.array([[d, -b], [-c, a]]) / det


class PointFilter:
    """A filterpy constant-velocity filter for one marker, state ``[u, du, v, dv]``.

    Time is counted in frames: ``du``, ``dv`` are pixels per frame.

    Args:
        config: Noise settings.
        position: First measured position ``(u, v)``, pixels.

    Examples:
        >>> from tissuerl.vision import KalmanConfig
        >>> from tissuerl.vision.filtering import PointFilter
        >>> f = PointFilter(KalmanConfig(), (10.0, 20.0))
        >>> for k in range(1, 6):
        ...     _ = f.predict()
        ...     f.update((10.0 + 2 * k, 20.0))
        >>> [round(float(x)) for x in f.predict()]  # extrapolates the 2 px/frame motion
        [22, 20]
    """

    def __init__(self, config: KalmanConfig, position: tuple[float, float] | np.ndarray) -> None:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = np.array(
            [[1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
        )
        kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
        kf.R = np.eye(2) * config.measurement_std_px**2
        # order_by_dim=True lays the state out as [u, du, v, dv], matching F and H above.
        kf.Q = Q_discrete_white_noise(
            dim=2, dt=1.0, var=config.accel_std_px**2, block_size=2, order_by_dim=True
        )
        # filterpy calls kf.inv on the 2x2 innovation covariance; the closed form is ~4x
        # faster than np.linalg.inv on such tiny matrices and keeps 6 markers well under 1 ms.
        kf.inv = _inv2x2
        self._kf = kf
        self._config = config
        self.reinit(position)

    def reinit(self, position: tuple[float, float] | np.ndarray) -> None:
        """Restarts the track at ``position`` (pixels) with zero velocity."""
        c = self._config
        self._kf.x = np.array([[position[0]], [0.0], [position[1]], [0.0]])
        self._kf.P = np.diag([c.measurement_std_px**2, c.initial_velocity_std_px**2] * 2).astype(
            np.float64
        )

    def predict(self) -> np.ndarray:
        """Advances one frame; returns the predicted ``(u, v)``, pixels."""
        self._kf.predict()
        return self.position

    def update(self, z: tuple[float, float] | np.ndarray) -> None:
        """Corrects with a measured ``(u, v)``, pixels."""
        self._kf.update(np.array([[z[0]], [z[1]]]))

    def freeze(self) -> None:
        """Zeroes the velocity, so a lost track stays where it was last believed to be."""
        self._kf.x[1, 0] = 0.0
        self._kf.x[3, 0] = 0.0

    @property
    def position(self) -> np.ndarray:
        """Current ``(u, v)`` estimate, pixels."""
        return np.array([self._kf.x[0, 0], self._kf.x[2, 0]])

    @property
    def velocity(self) -> np.ndarray:
        """Current ``(du, dv)`` estimate, pixels per frame."""
        return np.array([self._kf.x[1, 0], self._kf.x[3, 0]])
