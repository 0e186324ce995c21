"""Exact pinhole model of a MuJoCo camera: world points to pixels and back.

Pixel convention (design.md): ``(u, v)`` = (column, row), origin at the top-left, pixel centres
at integer coordinates, so the colour centroid of a rendered blob (the mean of its pixel
indices) is directly comparable with :meth:`PinholeCamera.project`.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

__all__ = ["PinholeCamera"]


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    """A fixed pinhole camera.

    Args:
        position: camera centre in the world, metres, shape ``[3]``.
        rotation: camera-to-world rotation, shape ``[3, 3]``; MuJoCo cameras look along their
            own -z with +y up in the image.
        fovy_deg: vertical field of view, degrees.
        width: image width, pixels.
        height: image height, pixels.
    """

    position: np.ndarray
    rotation: np.ndarray
    fovy_deg: float
    width: int
    height: int

    @classmethod
    def from_model(
        cls, model: mujoco.MjModel, data: mujoco.MjData, name: str, width: int, height: int
    ) -> PinholeCamera:
        """Read a named camera's pose and field of view from compiled MuJoCo model and data."""
        cam = model.camera(name)
        return cls(
            position=data.cam_xpos[cam.id].copy(),
            rotation=data.cam_xmat[cam.id].reshape(3, 3).copy(),
            fovy_deg=float(model.cam_fovy[cam.id]),
            width=width,
            height=height,
        )

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (the same along both axes: square pixels)."""
        return 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2)

    @property
    def centre_px(self) -> tuple[float, float]:
        """Principal point in pixels, with pixel centres at integer coordinates."""
        return self.width / 2 - 0.5, self.height / 2 - 0.5

    def intrinsic_matrix(self) -> np.ndarray:
        """OpenCV's camera matrix K, ``[3, 3]``: the focal length in pixels on the diagonal and
        the principal point at :attr:`centre_px`, so that with :meth:`world_to_camera`
        ``K @ (R @ X + t)``, divided by its last entry, is :meth:`project` of ``X``."""
        cx, cy = self.centre_px
        f = self.focal_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def world_to_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """The world-to-camera transform in OpenCV's camera convention (x right, y down, z
        forward along the optical axis), as ``X_cam = R @ X_world + t``.

        Returns:
            ``(R, t)``: a rotation ``[3, 3]`` and a translation ``[3]``, metres.
        """
        # MuJoCo's camera axes are x right, y up, z backward: OpenCV's are (x, -y, -z).
        rotation = (self.rotation * np.array([1.0, -1.0, -1.0])).T
        return rotation, -rotation @ np.asarray(self.position, dtype=np.float64)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project world points to pixels.

        Args:
            points: world points, metres, shape ``[..., 3]``.

        Returns:
            Pixels ``(u, v)``, shape ``[..., 2]``, float64.
        """
        cam = (np.asarray(points, dtype=np.float64) - self.position) @ self.rotation
        depth = -cam[..., 2]
        if np.any(depth <= 0):
            raise ValueError("a point lies behind the camera; it has no projection")
        cx, cy = self.centre_px
        f = self.focal_px
        return np.stack([cx + f * cam[..., 0] / depth, cy - f * cam[..., 1] / depth], axis=-1)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Distance of world points in front of the camera along its optical axis, metres,
        ``[...]`` for ``[..., 3]``."""
        return -((np.asarray(points, dtype=np.float64) - self.position) @ self.rotation)[..., 2]

    def vanishing_point(self, direction: np.ndarray) -> np.ndarray:
        """Where the images of world lines along ``direction`` ``[3]`` converge, pixels ``[2]``.

        Raises:
            ValueError: ``direction`` does not point away from the camera (its lines'
                images converge behind it, or never: parallel to the image plane).
        """
        d = np.asarray(direction, dtype=np.float64) @ self.rotation
        if -d[2] <= 1e-9 * np.linalg.norm(d):
            raise ValueError(
                f"direction {np.asarray(direction).tolist()} does not point away from the "
                "camera; pass the opposite direction"
            )
        cx, cy = self.centre_px
        f = self.focal_px
        return np.array([cx + f * d[0] / -d[2], cy - f * d[1] / -d[2]])

    def unproject_to_plane(self, pixels: np.ndarray, z: float) -> np.ndarray:
        """The world points on the horizontal plane ``z`` that project to the given pixels.

        Args:
            pixels: ``(u, v)`` pixels, shape ``[..., 2]``.
            z: height of the plane in the world, metres.

        Returns:
            World points, metres, shape ``[..., 3]``.
        """
        px = np.asarray(pixels, dtype=np.float64)
        cx, cy = self.centre_px
        f = self.focal_px
        ray_cam = np.stack(
            [(px[..., 0] - cx) / f, -(px[..., 1] - cy) / f, -np.ones(px.shape[:-1])], axis=-1
        )
        ray = ray_cam @ self.rotation.T
        if np.any(np.abs(ray[..., 2]) < 1e-12):
            raise ValueError("a pixel's ray is parallel to the plane")
        t = (z - self.position[2]) / ray[..., 2]
        return self.position + t[..., None] * ray
