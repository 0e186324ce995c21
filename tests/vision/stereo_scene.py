"""A small MuJoCo scene seen by a stereo pair, for the stereo tracker's tests.

Two cameras ``left`` / ``right`` with parallel optical axes looking straight down, 8 mm apart
along the world's x, 0.12 m above a pink tissue plane; emissive green spheres on the plane
(tissue points) and blue spheres above it (wrists), each a mocap body that a test moves.
The issue's 3-D tissue scene will have the same cameras; this one is only what the vision
side needs, with exactly known marker positions.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tissuerl.vision import StereoCalibration, opencv_pose_from_mujoco

WIDTH, HEIGHT = 644, 482
BASELINE_M = 0.008
HEIGHT_M = 0.12
FOVY_DEG = 45.0
TISSUE_RADIUS_M = 0.0015
ROBOT_RADIUS_M = 0.0018
#: Area limits for the spheres as this camera sees them (~7 px tissue, ~10 px wrist radius).
AREA_SCALE = 2.0

#: Default world positions, metres: 4 tissue points on the plane, 2 wrists 20 mm above it.
TISSUE_M = np.array(
    [[-0.012, -0.010, 0.0], [0.012, -0.010, 0.0], [-0.012, 0.010, 0.0], [0.012, 0.010, 0.0]]
) + (0.0, 0.0, TISSUE_RADIUS_M)
ROBOT_M = np.array([[-0.022, 0.018, 0.02], [0.022, 0.018, 0.02]])


def _xml(num_tissue: int, num_robot: int) -> str:
    bodies = []
    for i in range(num_tissue):
        bodies.append(
            f'<body name="tissue{i}" mocap="true" pos="0 0 0.0015">'
            f'<geom type="sphere" size="{TISSUE_RADIUS_M}" rgba="0 1 0 1" material="glow" '
            'contype="0" conaffinity="0"/></body>'
        )
    for i in range(num_robot):
        bodies.append(
            f'<body name="robot{i}" mocap="true" pos="0 0 0.02">'
            f'<geom type="sphere" size="{ROBOT_RADIUS_M}" rgba="0 0 1 1" material="glow" '
            'contype="0" conaffinity="0"/></body>'
        )
    half = BASELINE_M / 2
    return f"""
<mujoco model="stereo_markers">
  <visual><global offwidth="{WIDTH}" offheight="{HEIGHT}"/></visual>
  <asset><material name="glow" emission="1" specular="0" shininess="0"/></asset>
  <worldbody>
    <light pos="0 0 0.5" dir="0 0 -1" directional="true"/>
    <geom name="tissue" type="plane" size="0.1 0.1 0.01" rgba="0.85 0.55 0.6 1"/>
    <camera name="left" pos="{-half} 0 {HEIGHT_M}" fovy="{FOVY_DEG}"/>
    <camera name="right" pos="{half} 0 {HEIGHT_M}" fovy="{FOVY_DEG}"/>
    {"".join(bodies)}
  </worldbody>
</mujoco>
"""


class StereoScene:
    """The compiled scene, its renderer and its cameras' calibration.

    Args:
        num_tissue: Green tissue spheres.
        num_robot: Blue wrist spheres.
    """

    def __init__(self, num_tissue: int = 4, num_robot: int = 2) -> None:
        self.model = mujoco.MjModel.from_xml_string(_xml(num_tissue, num_robot))
        self.data = mujoco.MjData(self.model)
        self.num_tissue, self.num_robot = num_tissue, num_robot
        self.renderer = mujoco.Renderer(self.model, HEIGHT, WIDTH)
        mujoco.mj_forward(self.model, self.data)
        self.poses = {name: self.camera_pose(name) for name in ("left", "right")}
        (Kl, Rl, tl), (Kr, Rr, tr) = self.poses["left"], self.poses["right"]
        self.calibration = StereoCalibration.from_poses(Kl, Rl, tl, Kr, Rr, tr, (WIDTH, HEIGHT))

    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """OpenCV ``(K, R, t)`` of a camera, world-to-camera, t in metres."""
        cam = self.model.camera(name)
        return opencv_pose_from_mujoco(
            self.data.cam_xpos[cam.id],
            self.data.cam_xmat[cam.id],
            float(self.model.cam_fovy[cam.id]),
            (WIDTH, HEIGHT),
        )

    def set(self, tissue_m: np.ndarray, robot_m: np.ndarray) -> None:
        """Moves the spheres to world positions, metres."""
        self.data.mocap_pos[: self.num_tissue] = tissue_m
        self.data.mocap_pos[self.num_tissue :] = robot_m
        mujoco.mj_kinematics(self.model, self.data)

    def render(self, camera: str) -> np.ndarray:
        self.renderer.update_scene(self.data, camera=camera)
        return self.renderer.render()

    def pair(self, tissue_m: np.ndarray, robot_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Left and right frames with the spheres at these world positions, metres."""
        self.set(tissue_m, robot_m)
        return self.render("left"), self.render("right")

    def to_left_mm(self, world_m: np.ndarray) -> np.ndarray:
        """World points, metres -> millimetres in the left camera's OpenCV frame."""
        _, R, t = self.poses["left"]
        return (np.asarray(world_m) @ R.T + t) * 1000.0

    def exact_px(self, world_m: np.ndarray, camera: str) -> np.ndarray:
        """Exact pinhole projection in MuJoCo's own convention (camera looks along its -z,
        +y up), independent of the OpenCV conversion under test, pixels."""
        cam = self.model.camera(camera)
        xmat = self.data.cam_xmat[cam.id].reshape(3, 3)
        p = (np.asarray(world_m) - self.data.cam_xpos[cam.id]) @ xmat
        f = 0.5 * HEIGHT / np.tan(np.radians(self.model.cam_fovy[cam.id]) / 2)
        depth = -p[:, 2]
        return np.stack(
            [(WIDTH / 2 - 0.5) + f * p[:, 0] / depth, (HEIGHT / 2 - 0.5) - f * p[:, 1] / depth],
            axis=1,
        )

    def close(self) -> None:
        self.renderer.close()
