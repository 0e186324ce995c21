"""Parameters of the 3-D tissue scene (a sheet under gravity on a support, seen in stereo).

Kept apart from the MJCF builder (:mod:`tissuerl.envs.scene3d`, which re-exports these names),
as :mod:`tissuerl.envs.scene_config` is for the planar scene. The lattice naming
(:func:`~tissuerl.envs.scene_config.node_name`) and the edge names are the planar scene's.
"""

from __future__ import annotations

import dataclasses
import math

from tissuerl.envs.scene_config import EDGES

__all__ = ["Scene3DConfig"]


@dataclasses.dataclass(frozen=True)
class Scene3DConfig:
    """Physical and visual parameters of the 3-D tissue scene.

    World frame (metres): z up, the support's top face at z = 0, the sheet centred over the
    origin with x to the right and y away from the viewer (up in both images). The sheet's
    right part overhangs the support's right edge by ``overhang_m`` and drapes over it.

    Args:
        nodes: lattice nodes along x and y, boundary included.
        size_m: sheet width (x) and depth (y) at rest, metres.
        mass_kg: total tissue mass, spread evenly over the nodes, kg.
        stiffness: stiffness of every lattice spring (structural and shear), N/m.
        bend_stiffness_factor: stiffness of the springs spanning two cells (rows, columns and
            diagonals) relative to ``stiffness``; they keep the sheet from crumpling.
        damping: viscous damping of each node against the world, per slide axis, N s/m.
        friction: Coulomb friction coefficient between the node spheres and the support.
        node_radius_m: radius of the node spheres, metres: half the sheet's thickness (the
            nodes rest on the support with their centres this high).
        fixed_edges: which edges of the sheet are attached (fixed nodes, no joints): any of
            ``"top"`` (+y), ``"bottom"`` (-y), ``"left"`` (-x), ``"right"`` (+x).
        overhang_m: how far the sheet's right edge reaches past the support's right edge at
            rest, metres (0: fully supported).
        support_margin_m: how far the support reaches past the sheet's other three edges,
            metres.
        support_depth_m: height of the support box below its top face, metres.
        grip_stiffness: stiffness of each gripper's attraction to its patch, N/m (shared
            over the patch's nodes).
        grasp_uv: grasp points as fractions of the sheet, (0, 0) top-left as seen in the
            images, one per arm.
        grasp_patch: the jaws hold the (2 g + 1)^2 nodes around each grasp node.
        tissue_uv: tissue points (green sphere markers on nodes) as fractions of the sheet.
        timestep: physics time step, seconds.
        marker_radius_m: radius of the green tissue marker spheres, metres.
        wrist_radius_m: radius of the blue wrist marker spheres, metres.
        wrist_height_m: height of the wrist marker's centre above the jaws, metres.
        jaw_radius_m: radius of the gripper's body (a cylinder from the jaws to the wrist),
            metres; it keeps this far from the support's sides.
        camera_height_m: height of the stereo camera's centres above the support top, metres.
        stereo_baseline_m: distance between the two camera centres, along the image x axis,
            metres.
        camera_pitch_deg: tilt of both cameras about the baseline, degrees; positive looks
            towards +y (the support's far side). Both optical axes stay parallel (rectified).
        fovy_deg: vertical field of view of each camera, degrees.
        image_width: rendered image width, pixels.
        image_height: rendered image height, pixels.
        settle_s: simulated time the sheet settles under gravity (grippers at their grasp
            points) to make the rest state, seconds.
    """

    nodes: tuple[int, int] = (11, 9)
    size_m: tuple[float, float] = (0.10, 0.08)
    # A 3 mm sheet of soft tissue (density ~1,050 kg/m^3): 3.2 kg/m^2 over 0.008 m^2 = 25 g.
    mass_kg: float = 0.025
    # Soft tissue's Young's modulus is ~1-10 kPa (liver, fat) to ~100 kPa (skin); a square
    # lattice with diagonals has an in-plane modulus of about k / t (t the thickness), so
    # 10 N/m is a 3 mm sheet of ~3 kPa. The springs are integrated explicitly: a node's
    # highest frequency, about sqrt(8 k (1 + bend) / m_node), times the step must stay below
    # 2; here 0.86 at the 2 ms step (see timestep).
    stiffness: float = 10.0
    bend_stiffness_factor: float = 0.2
    # The planar scene's node time constant m / b = 20 ms, kept: 0.25 g / 0.01 N s/m = 25 ms.
    damping: float = 0.01
    # Wet tissue on an organ or a glove-dry table: ~0.1-0.5; the middle of that range.
    friction: float = 0.3
    node_radius_m: float = 0.0015
    fixed_edges: tuple[str, ...] = ("left",)
    # One and a half cells: the last two columns hang over the edge (the flap sags ~17 mm),
    # the column before them lies 5 mm inside it. A longer flap hangs straight down (a 3 mm
    # sheet of ~3 kPa bends over ~6 mm under its own weight, (D / q)^(1/3)), edge-on to the
    # cameras above, so markers on it would hide behind the support's edge.
    overhang_m: float = 0.015
    support_margin_m: float = 0.01
    support_depth_m: float = 0.03
    grip_stiffness: float = 20.0
    # Both grasps on the supported part, their patches 1.5 cells short of the edge, so that
    # lifting the wrists tents the sheet (the markers beside them rise by several mm) and
    # sliding them drags it, while the jaws never hang beyond the support.
    grasp_uv: tuple[tuple[float, float], ...] = ((0.6, 0.25), (0.6, 0.75))
    grasp_patch: int = 1
    # Two markers beside the grasp patches (towards the attached edge), one between the
    # grasps, one 5 mm inside the support's edge. Measured, lifting both wrists 10 mm raises
    # the first three by 2.2, 2.2 and 5.3 mm; sliding them 10 mm moves all four by 3-4 mm
    # along x or 4.5-8.4 mm along y (they then also lift, a 10 mm lift held).
    tissue_uv: tuple[tuple[float, float], ...] = ((0.4, 0.25), (0.4, 0.75), (0.6, 0.5), (0.8, 0.5))
    timestep: float = 0.002
    marker_radius_m: float = 0.0018
    wrist_radius_m: float = 0.0025
    wrist_height_m: float = 0.01
    jaw_radius_m: float = 0.0035
    camera_height_m: float = 0.12
    # A stereo laparoscope's baseline is ~4-10 mm (e.g. the da Vinci's 12 mm scope: ~5 mm).
    stereo_baseline_m: float = 0.008
    camera_pitch_deg: float = 0.0
    # 45 degrees at 0.12 m sees 0.133 x 0.099 m on the support top: the 0.10 x 0.08 m sheet
    # with >= 10 mm to spare on every side, for the baseline's +-4 mm offset and for wrists
    # raised towards the camera.
    fovy_deg: float = 45.0
    image_width: int = 644
    image_height: int = 482
    settle_s: float = 1.5

    def __post_init__(self) -> None:
        nx, ny = self.nodes
        if nx < 3 or ny < 3:
            raise ValueError(f"Scene3DConfig.nodes must be at least (3, 3), got {self.nodes}")
        for name in (
            "mass_kg",
            "stiffness",
            "grip_stiffness",
            "timestep",
            "node_radius_m",
            "marker_radius_m",
            "wrist_radius_m",
            "wrist_height_m",
            "jaw_radius_m",
            "camera_height_m",
            "stereo_baseline_m",
            "support_depth_m",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(
                    f"Scene3DConfig.{name} must be positive, got {getattr(self, name)}"
                )
        for name in ("damping", "friction", "bend_stiffness_factor", "overhang_m", "settle_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"Scene3DConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.overhang_m >= self.size_m[0]:
            raise ValueError(
                f"Scene3DConfig.overhang_m ({self.overhang_m} m) must be less than the sheet "
                f"width ({self.size_m[0]} m): part of the sheet must lie on the support"
            )
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"Scene3DConfig.fovy_deg must lie in (0, 180), got {self.fovy_deg}")
        if not -45.0 <= self.camera_pitch_deg <= 45.0:
            raise ValueError(
                "Scene3DConfig.camera_pitch_deg must lie in [-45, 45] degrees (the cameras look "
                f"down at the sheet), got {self.camera_pitch_deg}"
            )
        for label, points in (("grasp_uv", self.grasp_uv), ("tissue_uv", self.tissue_uv)):
            if len(points) == 0:
                raise ValueError(f"Scene3DConfig.{label} needs at least one point")
            for u, v in points:
                if not (0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
                    raise ValueError(
                        f"Scene3DConfig.{label} point {(u, v)} must lie on the sheet "
                        "(fractions in [0, 1])"
                    )
        unknown = set(self.fixed_edges) - set(EDGES)
        if unknown:
            raise ValueError(
                f"Scene3DConfig.fixed_edges: unknown edges {sorted(unknown)}; use {EDGES}"
            )
        if not self.fixed_edges:
            raise ValueError("Scene3DConfig.fixed_edges: at least one edge must be attached")

    # -- lattice ---------------------------------------------------------------------------
    def node_index(self, uv: tuple[float, float]) -> tuple[int, int]:
        """The (column, row) of the lattice node nearest a sheet fraction, row 0 at the top."""
        nx, ny = self.nodes
        return int(round(uv[0] * (nx - 1))), int(round(uv[1] * (ny - 1)))

    def node_rest_xyz(self, col: int, row: int) -> tuple[float, float, float]:
        """World position (metres) of node (col, row) in the flat sheet the model is built in
        (before it settles); row 0 is the far edge (+y)."""
        nx, ny = self.nodes
        w, h = self.size_m
        return -w / 2 + w * col / (nx - 1), h / 2 - h * row / (ny - 1), self.node_radius_m

    def is_fixed(self, col: int, row: int) -> bool:
        """Whether lattice node (col, row) is attached (on one of the ``fixed_edges``)."""
        nx, ny = self.nodes
        on = {"left": col == 0, "right": col == nx - 1, "top": row == 0, "bottom": row == ny - 1}
        return any(on[edge] for edge in self.fixed_edges)

    @property
    def cell_m(self) -> tuple[float, float]:
        """Rest spacing of the lattice along x and y, metres."""
        nx, ny = self.nodes
        return self.size_m[0] / (nx - 1), self.size_m[1] / (ny - 1)

    # -- support and cameras ---------------------------------------------------------------
    @property
    def support_box(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The support's lower and upper corners in the world, metres (top face at z = 0)."""
        w, h = self.size_m
        m = self.support_margin_m
        return (-w / 2 - m, -h / 2 - m, -self.support_depth_m), (
            w / 2 - self.overhang_m,
            h / 2 + m,
            0.0,
        )

    @property
    def focal_px(self) -> float:
        """Focal length of both cameras, pixels."""
        return 0.5 * self.image_height / math.tan(math.radians(self.fovy_deg) / 2)

    @property
    def disparity_px(self) -> float:
        """Disparity of a point on the support top (at ``camera_height_m``), pixels."""
        return self.focal_px * self.stereo_baseline_m / self.camera_height_m

    @property
    def depth_per_px_m(self) -> float:
        """Depth change per pixel of disparity at the support top, metres (Z^2 / (f B))."""
        return self.camera_height_m**2 / (self.focal_px * self.stereo_baseline_m)
