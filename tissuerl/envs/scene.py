"""MJCF builder for the simulated tissue scene (physics only: no task logic here).

The tissue is a planar lattice of point masses joined by springs, the same skeleton as the
paper's CHAI3D GEL model ("a predefined number of spheres" with mass, spring and damper
coefficients). We chose a lattice of bodies over a MuJoCo flex sheet because (a) it is cheap:
this 13 x 13 lattice with two slide joints per node and no contacts costs about 19 ms per
0.5 s control period here (``benchmarks/bench_env.py``), against about 70 ms for a 15 x 15
flex sheet in the project's feasibility probe (not re-measured at equal size), (b) its
parameters are exactly the paper's (node mass, spring stiffness, damping), and (c) an
inverted element is easy to detect: the signed area of each lattice triangle stays positive.

Layout (world frame, metres): the sheet lies in the plane z = 0, centred at the origin, x to the
right and y up as seen by the top-down camera. Boundary nodes are fixed (they carry no joints);
interior nodes slide in x and y. Each gripper is a mocap body whose site is tied to its grasp
node by a zero-length tendon spring, so the attraction is proportional to distance (the paper's
model). Four tissue nodes carry flat green marker discs, the grippers carry blue wrist discs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from dm_control import mjcf

__all__ = ["SceneConfig", "build_scene", "node_name", "lattice_triangles"]

GREEN = (0.0, 1.0, 0.0, 1.0)
BLUE = (0.0, 0.0, 1.0, 1.0)
TISSUE_RGBA = (0.86, 0.55, 0.55, 1.0)
GRIPPER_RGBA = (0.55, 0.55, 0.58, 1.0)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Physical and visual parameters of the tissue scene.

    Args:
        nodes: lattice nodes along x and y, boundary included.
        size_m: sheet width and height in metres.
        mass_kg: total tissue mass, spread evenly over the nodes.
        stiffness: spring stiffness of every lattice spring (structural and shear), N/m.
        damping: viscous damping of each node against the world, N s/m.
        grip_stiffness: stiffness of the gripper-to-node attraction, N/m.
        grasp_uv: grasp points as fractions of the sheet, (0, 0) top-left, one per arm.
        grasp_patch: the jaws hold the (2 g + 1)^2 nodes around each grasp node.
        tissue_uv: tissue points (the markers) as fractions of the sheet.
        timestep: physics time step, seconds.
        marker_radius_m: radius of the tissue marker discs.
        wrist_radius_m: radius of the wrist marker discs.
        wrist_height_m: height of the wrist disc above the sheet (the gripper's top).
        camera_height_m: height of the top-down camera above the sheet.
        image_width: rendered image width in pixels.
        image_height: rendered image height in pixels.
        fovy_deg: vertical field of view of the camera, degrees.
    """

    nodes: tuple[int, int] = (13, 13)
    size_m: tuple[float, float] = (0.16, 0.12)
    mass_kg: float = 0.35
    stiffness: float = 10.0
    damping: float = 0.1
    grip_stiffness: float = 100.0
    # The paper task's scene: held at two interior patches, with the four markers placed so
    # that they move by tens of pixels while the wrists stay in their squares.
    grasp_uv: tuple[tuple[float, float], ...] = ((4 / 12, 7 / 12), (8 / 12, 7 / 12))
    tissue_uv: tuple[tuple[float, float], ...] = (
        (3 / 12, 4 / 12),
        (9 / 12, 4 / 12),
        (6 / 12, 5 / 12),
        (6 / 12, 10 / 12),
    )
    grasp_patch: int = 1
    timestep: float = 0.005
    marker_radius_m: float = 0.0018
    wrist_radius_m: float = 0.0022
    wrist_height_m: float = 0.01
    camera_height_m: float = 0.3
    image_width: int = 644
    image_height: int = 482
    fovy_deg: float = 26.0

    def __post_init__(self) -> None:
        nx, ny = self.nodes
        if nx < 3 or ny < 3:
            raise ValueError(f"SceneConfig.nodes must be at least (3, 3), got {self.nodes}")
        for name in ("mass_kg", "stiffness", "grip_stiffness", "timestep"):
            if getattr(self, name) <= 0:
                raise ValueError(f"SceneConfig.{name} must be positive, got {getattr(self, name)}")
        if self.damping < 0:
            raise ValueError(f"SceneConfig.damping must be >= 0, got {self.damping}")
        for label, points in (("grasp_uv", self.grasp_uv), ("tissue_uv", self.tissue_uv)):
            if len(points) == 0:
                raise ValueError(f"SceneConfig.{label} needs at least one point")
            for u, v in points:
                if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
                    raise ValueError(
                        f"SceneConfig.{label} point {(u, v)} must lie strictly inside the sheet "
                        "(fractions in (0, 1)), away from the fixed boundary"
                    )

    def node_index(self, uv: tuple[float, float]) -> tuple[int, int]:
        """The (column, row) of the lattice node nearest a sheet fraction, row 0 at the top."""
        nx, ny = self.nodes
        col = int(round(uv[0] * (nx - 1)))
        row = int(round(uv[1] * (ny - 1)))
        return min(max(col, 1), nx - 2), min(max(row, 1), ny - 2)

    def node_rest_xy(self, col: int, row: int) -> tuple[float, float]:
        """World position (metres) of node (col, row) at rest; row 0 is the top edge (+y)."""
        nx, ny = self.nodes
        w, h = self.size_m
        return -w / 2 + w * col / (nx - 1), h / 2 - h * row / (ny - 1)


def node_name(col: int, row: int) -> str:
    """Name of the body (and site) of lattice node (col, row)."""
    return f"n{col}_{row}"


def lattice_triangles(nodes: Sequence[int]) -> np.ndarray:
    """Triangles (as node flat indices, row-major, counter-clockwise in the world) of the lattice.

    Each lattice cell contributes the four triangles of its two diagonal splits, so a fold along
    either diagonal shows up as a negative signed area.
    """
    nx, ny = nodes
    tris = []
    for row in range(ny - 1):
        for col in range(nx - 1):
            a = row * nx + col  # top-left
            b = a + 1  # top-right
            c = a + nx  # bottom-left
            d = c + 1  # bottom-right
            # World y points up and row grows downwards, so (c, d, b) is counter-clockwise.
            tris += [(c, d, b), (c, b, a), (c, d, a), (d, b, a)]
    return np.asarray(tris, dtype=np.int64)


def _is_boundary(col: int, row: int, nodes: tuple[int, int]) -> bool:
    nx, ny = nodes
    return col in (0, nx - 1) or row in (0, ny - 1)


def build_scene(cfg: SceneConfig) -> mjcf.RootElement:
    """Build the MJCF model of the tissue scene.

    Args:
        cfg: scene parameters.

    Returns:
        The dm_control MJCF root; compile it with ``mjcf.Physics.from_mjcf_model``.
    """
    root = mjcf.RootElement(model="tissue")
    _add_options_and_camera(root, cfg)
    marker_nodes = _add_nodes(root, cfg)
    _add_springs(root, cfg)
    _add_grippers(root, cfg, marker_nodes)
    root.asset.add("material", name="emissive", emission=1.0, specular=0, shininess=0)
    for geom in root.find_all("geom"):
        if geom.name and "marker" in geom.name:
            geom.material = "emissive"
    return root


def _add_options_and_camera(root: mjcf.RootElement, cfg: SceneConfig) -> None:
    """Physics options, rendering quality, the floor and the top-down camera."""
    root.compiler.angle = "radian"
    # Contacts are off: the sheet is planar and the grippers act through springs only.
    root.option.set_attributes(timestep=cfg.timestep, integrator="implicitfast", gravity=(0, 0, 0))
    root.option.flag.contact = "disable"
    getattr(root.visual, "global").set_attributes(
        offwidth=max(cfg.image_width, 640), offheight=max(cfg.image_height, 480)
    )
    # Coarse tessellation: the ~570 springs and 169 nodes dominate software (llvmpipe)
    # rendering, and 8 slices render about 7x faster than MuJoCo's default 28 while the flat,
    # symmetric marker discs keep their exact centroids. Multisampling stays on: anti-aliased
    # marker edges give the tracker sub-pixel centroids.
    root.visual.quality.set_attributes(offsamples=4, numslices=8, numstacks=4)
    root.visual.headlight.set_attributes(ambient=(0.5, 0.5, 0.5), diffuse=(0.5, 0.5, 0.5))
    root.visual.map.znear = 0.01

    world = root.worldbody
    world.add(
        "geom",
        name="floor",
        type="plane",
        size=(0.5, 0.5, 0.01),
        pos=(0, 0, -0.004),
        rgba=(0.16, 0.16, 0.17, 1),
        contype=0,
        conaffinity=0,
    )
    world.add(
        "camera",
        name="top",
        pos=(0, 0, cfg.camera_height_m),
        fovy=cfg.fovy_deg,
        xyaxes=(1, 0, 0, 0, 1, 0),
    )


def _add_nodes(root: mjcf.RootElement, cfg: SceneConfig) -> dict[tuple[int, int], int]:
    """The lattice's point masses and the tissue markers; returns ``{(col, row): marker}``."""
    nx, ny = cfg.nodes
    world = root.worldbody
    node_mass = cfg.mass_kg / (nx * ny)
    node_radius = 0.18 * min(cfg.size_m[0] / (nx - 1), cfg.size_m[1] / (ny - 1))
    marker_z = node_radius + 0.0005
    marker_nodes = {cfg.node_index(uv): i for i, uv in enumerate(cfg.tissue_uv)}
    for row in range(ny):
        for col in range(nx):
            x, y = cfg.node_rest_xy(col, row)
            name = node_name(col, row)
            body = world.add("body", name=name, pos=(x, y, 0))
            if not _is_boundary(col, row, cfg.nodes):
                body.add(
                    "joint", name=f"{name}_x", type="slide", axis=(1, 0, 0), damping=cfg.damping
                )
                body.add(
                    "joint", name=f"{name}_y", type="slide", axis=(0, 1, 0), damping=cfg.damping
                )
            # Every element gets a name: dm_control numbers unnamed ones by searching the whole
            # tree, which makes XML generation quadratic in the lattice size.
            body.add(
                "geom",
                name=f"{name}_g",
                type="sphere",
                size=(node_radius,),
                mass=node_mass,
                rgba=TISSUE_RGBA,
                contype=0,
                conaffinity=0,
            )
            body.add("site", name=name, size=(node_radius * 0.5,), rgba=(0, 0, 0, 0))
            if (col, row) in marker_nodes:
                i = marker_nodes[(col, row)]
                # A flat disc parallel to the image plane projects to a circle centred on the
                # projection of its centre, so its colour centroid is the exact projection. It
                # sits just above the node sphere, which would otherwise show through it.
                body.add(
                    "geom",
                    name=f"tissue_marker{i}",
                    type="cylinder",
                    size=(cfg.marker_radius_m, 0.0002),
                    pos=(0, 0, marker_z),
                    rgba=GREEN,
                    contype=0,
                    conaffinity=0,
                    mass=0,
                )
                body.add(
                    "site",
                    name=f"tissue_point{i}",
                    pos=(0, 0, marker_z),
                    size=(0.001,),
                    rgba=(0, 0, 0, 0),
                )
    if len(marker_nodes) != len(cfg.tissue_uv):
        raise ValueError(f"two tissue points fall on the same lattice node: {cfg.tissue_uv}")
    return marker_nodes


def _add_springs(root: mjcf.RootElement, cfg: SceneConfig) -> None:
    """Structural and shear springs between neighbouring nodes (not between fixed ones)."""
    nx, ny = cfg.nodes
    spring = dict(stiffness=cfg.stiffness, width=0.0006, rgba=TISSUE_RGBA)
    for row in range(ny):
        for col in range(nx):
            neighbours = [(col + 1, row), (col, row + 1), (col + 1, row + 1), (col - 1, row + 1)]
            for c2, r2 in neighbours:
                if not (0 <= c2 < nx and 0 <= r2 < ny):
                    continue
                if _is_boundary(col, row, cfg.nodes) and _is_boundary(c2, r2, cfg.nodes):
                    continue  # both ends fixed: the spring would do nothing
                tendon = root.tendon.add("spatial", name=f"s{col}_{row}_{c2}_{r2}", **spring)
                tendon.add("site", site=node_name(col, row))
                tendon.add("site", site=node_name(c2, r2))


def _add_grippers(
    root: mjcf.RootElement, cfg: SceneConfig, marker_nodes: dict[tuple[int, int], int]
) -> None:
    """Mocap grippers with their wrist markers, each holding a patch of nodes by springs."""
    world = root.worldbody
    grasp_nodes = [cfg.node_index(uv) for uv in cfg.grasp_uv]
    if len(set(grasp_nodes)) != len(grasp_nodes) or set(grasp_nodes) & set(marker_nodes):
        raise ValueError("grasp points must be distinct lattice nodes that carry no marker")
    for i, (col, row) in enumerate(grasp_nodes):
        x, y = cfg.node_rest_xy(col, row)
        grip = world.add("body", name=f"gripper{i}", mocap=True, pos=(x, y, 0))
        grip.add(
            "geom",
            name=f"gripper{i}_g",
            type="cylinder",
            size=(0.0035, cfg.wrist_height_m / 2),
            pos=(0, 0, cfg.wrist_height_m / 2),
            rgba=GRIPPER_RGBA,
            contype=0,
            conaffinity=0,
        )
        grip.add(
            "geom",
            name=f"wrist_marker{i}",
            type="cylinder",
            size=(cfg.wrist_radius_m, 0.0002),
            pos=(0, 0, cfg.wrist_height_m + 0.0002),
            rgba=BLUE,
            contype=0,
            conaffinity=0,
        )
        grip.add(
            "site",
            name=f"wrist{i}",
            pos=(0, 0, cfg.wrist_height_m + 0.0002),
            size=(0.001,),
            rgba=(0, 0, 0, 0),
        )
        # The jaws hold a small patch of nodes, not one node: a force on a single node of a
        # spring lattice pushes it between its neighbours (an inverted element) long before the
        # sheet around it moves.
        patch = [
            (col + dc, row + dr)
            for dr in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
            for dc in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
        ]
        for c2, r2 in patch:
            if _is_boundary(c2, r2, cfg.nodes):
                raise ValueError(f"grasp point {cfg.grasp_uv[i]} is too close to the boundary")
            x2, y2 = cfg.node_rest_xy(c2, r2)
            site = grip.add(
                "site",
                name=f"grip{i}_{c2}_{r2}",
                pos=(x2 - x, y2 - y, 0),
                size=(0.001,),
                rgba=(0, 0, 0, 0),
            )
            tendon = root.tendon.add(
                "spatial",
                name=f"grip{i}_{c2}_{r2}",
                stiffness=cfg.grip_stiffness / len(patch),
                springlength=(0, 0),
                width=0.0003,
                rgba=(1, 1, 0, 0),
            )
            tendon.add("site", site=site.name)
            tendon.add("site", site=node_name(c2, r2))
