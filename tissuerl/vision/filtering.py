"""Constant-velocity Kalman filters (filterpy) for marker tracks: in the image (pixels) and in
3-D (millimetres, for a stereo pair)."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tissuerl.vision.config import KalmanConfig

__all__ = ["PointFilter", "PointFilter3D"]


def _inv2x2(m: np.ndarray) -> np.ndarray:
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    det = a * d - b * c
    return np.array([[d, -b], [-c, a]]) / det


def _inv3x3(m: np.ndarray) -> np.ndarray:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    return (
        np.array(
            [
                [A, c * h - b * i, b * f - c * e],
                [B, a * i - c * g, c * d - a * f],
                [C, b * g - a * h, a * e - b * d],
            ]
        )
        / det
    )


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


class PointFilter3D:
    """A filterpy constant-velocity filter for one marker in 3-D, state ``[x, dx, y, dy, z, dz]``.

    The 3-D twin of :class:`PointFilter`: time in frames, positions in millimetres (the left
    camera's frame for a stereo pair), velocities in millimetres per frame. The measurement
    covariance is given with each update, since a triangulated point's depth is far less
    certain than its lateral position and both grow with distance.

    Args:
        accel_std_mm: Standard deviation of the unmodelled acceleration, mm per frame^2.
        initial_velocity_std_mm: Standard deviation of the velocity at first sight, mm per
            frame.
        position: First position ``(x, y, z)``, mm.
        position_cov: [3, 3] covariance of ``position``, mm^2.

    Examples:
        >>> import numpy as np
        >>> f = PointFilter3D(1.0, 5.0, (0.0, 0.0, 100.0), np.eye(3) * 0.01)
        >>> for k in range(1, 6):
        ...     _ = f.predict()
        ...     f.update((0.5 * k, 0.0, 100.0), np.eye(3) * 0.01)
        >>> np.round(f.predict(), 1)  # extrapolates the 0.5 mm/frame motion
        array([  3.,   0., 100.])
    """

    def __init__(
        self,
        accel_std_mm: float,
        initial_velocity_std_mm: float,
        position: tuple[float, float, float] | np.ndarray,
        position_cov: np.ndarray,
    ) -> None:
        kf = KalmanFilter(dim_x=6, dim_z=3)
        block = np.array([[1.0, 1.0], [0.0, 1.0]])
        kf.F = np.kron(np.eye(3), block)
        kf.H = np.kron(np.eye(3), np.array([[1.0, 0.0]]))
        kf.Q = Q_discrete_white_noise(
            dim=2, dt=1.0, var=accel_std_mm**2, block_size=3, order_by_dim=True
        )
        kf.inv = _inv3x3  # the closed form is several times faster than np.linalg.inv here
        self._kf = kf
        self._v0 = initial_velocity_std_mm
        self.reinit(position, position_cov)

    def reinit(self, position: tuple[float, float, float] | np.ndarray, position_cov: np.ndarray):
        """Restarts the track at ``position`` (mm, covariance ``position_cov`` mm^2) at rest."""
        x = np.zeros((6, 1))
        x[0::2, 0] = np.asarray(position, np.float64)
        P = np.eye(6) * self._v0**2
        P[0::2, 0::2] = position_cov
        self._kf.x, self._kf.P = x, P

    def predict(self) -> np.ndarray:
        """Advances one frame; returns the predicted ``(x, y, z)``, mm."""
        self._kf.predict()
        return self.position

    def update(self, z: tuple[float, float, float] | np.ndarray, cov: np.ndarray) -> None:
        """Corrects with a triangulated ``(x, y, z)``, mm, of covariance ``cov`` [3, 3] mm^2."""
        self._kf.update(np.asarray(z, np.float64).reshape(3, 1), R=cov)

    def freeze(self) -> None:
        """Zeroes the velocity, so a lost track stays where it was last believed to be."""
        self._kf.x[1::2, 0] = 0.0

    @property
    def position(self) -> np.ndarray:
        """Current ``(x, y, z)`` estimate, mm."""
        return self._kf.x[0::2, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        """Current ``(dx, dy, dz)`` estimate, mm per frame."""
        return self._kf.x[1::2, 0].copy()
