"""PinholeCamera's OpenCV view (K, R, t) agrees with its own projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tissuerl.envs import PinholeCamera


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _camera(seed: int) -> PinholeCamera:
    rng = np.random.default_rng(seed)
    return PinholeCamera(
        position=rng.uniform(-0.2, 0.2, 3),
        rotation=_rotation(rng),
        fovy_deg=float(rng.uniform(20, 70)),
        width=644,
        height=482,
    )


def _points_in_front(cam: PinholeCamera, n: int, seed: int) -> np.ndarray:
    """World points 0.05-0.3 m in front of the camera, spread over its view."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.05, 0.3, n)
    lateral = rng.uniform(-0.3, 0.3, (n, 2)) * depth[:, None]
    local = np.column_stack([lateral, -depth])  # MuJoCo camera axes: it looks along -z
    return cam.position + local @ cam.rotation.T


@pytest.mark.parametrize("seed", range(5))
def test_k_r_t_reproduce_project(seed):
    cam = _camera(seed)
    points = _points_in_front(cam, 50, seed)
    K = cam.intrinsic_matrix()
    R, t = cam.world_to_camera()
    cam_xyz = points @ R.T + t
    np.testing.assert_allclose(cam_xyz[:, 2], cam.depth(points), atol=1e-12)  # z forward
    hom = cam_xyz @ K.T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], cam.project(points), atol=1e-9)
    # OpenCV itself agrees (its projectPoints takes the same K, R, t).
    px, _ = cv2.projectPoints(points, cv2.Rodrigues(R)[0], t, K, None)
    np.testing.assert_allclose(px[:, 0], cam.project(points), atol=1e-6)


def test_world_to_camera_is_a_rigid_transform_with_opencv_axes():
    cam = PinholeCamera(
        position=np.array([0.01, -0.02, 0.12]),
        rotation=np.eye(3),
        fovy_deg=45.0,
        width=644,
        height=482,
    )
    R, t = cam.world_to_camera()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ cam.position + t, 0.0, atol=1e-15)  # the centre is the origin
    # A camera looking straight down (MuJoCo's identity axes): world +x is image right, world
    # +y is image up (OpenCV -y), world down is forward (+z).
    np.testing.assert_allclose(R, np.diag([1.0, -1.0, -1.0]))


def test_intrinsic_matrix_uses_focal_and_principal_point():
    cam = _camera(0)
    K = cam.intrinsic_matrix()
    cx, cy = cam.centre_px
    np.testing.assert_allclose(K, [[cam.focal_px, 0, cx], [0, cam.focal_px, cy], [0, 0, 1]])
    # The optical axis projects onto the principal point.
    R, t = cam.world_to_camera()
    on_axis = cam.position + 0.1 * (R.T @ np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(cam.project(on_axis), [cx, cy], atol=1e-9)
