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

import math

import numpy as np
from dm_control import mjcf

from tissuerl.envs.scene_config import SceneConfig, is_boundary, lattice_triangles, node_name

__all__ = ["SceneConfig", "build_scene", "lattice_triangles", "node_name", "shaft_axis"]

GREEN = (0.0, 1.0, 0.0, 1.0)
BLUE = (0.0, 0.0, 1.0, 1.0)
TISSUE_RGBA = (0.86, 0.55, 0.55, 1.0)
GRIPPER_RGBA = (0.55, 0.55, 0.58, 1.0)
SHAFT_RGBA = (0.4, 0.4, 0.43, 1.0)  # stainless steel in shade: grey, far from green and blue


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
    make_markers_emissive(root)
    return root


def make_markers_emissive(root: mjcf.RootElement) -> None:
    """Give every ``*marker*`` geom an emissive material: markers keep their exact colour
    under any lighting, which the trackers' colour classes rely on."""
    root.asset.add("material", name="emissive", emission=1.0, specular=0, shininess=0)
    for geom in root.find_all("geom"):
        if geom.name and "marker" in geom.name:
            geom.material = "emissive"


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
    x, y = cfg.camera_xy_m
    world.add(
        "camera",
        name="top",
        pos=(x, y, cfg.camera_height_m),
        fovy=cfg.fovy_deg,
        xyaxes=_camera_axes(cfg.camera_yaw_deg),
    )


def _camera_axes(yaw_deg: float) -> tuple[float, ...]:
    """The camera's image x and y axes in the world, turned by ``yaw_deg`` about the vertical.

    MuJoCo cameras look along their own -z, so yaw about the world z is a rotation about the
    optical axis. Zero yaw gives exactly the axes of the unrotated camera.
    """
    if yaw_deg == 0.0:
        return (1, 0, 0, 0, 1, 0)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return (c, s, 0, -s, c, 0)


def _add_nodes(root: mjcf.RootElement, cfg: SceneConfig) -> dict[tuple[int, int], int]:
    """The lattice's point masses and the tissue markers; returns ``{(col, row): marker}``."""
    nx, ny = cfg.nodes
    world = root.worldbody
    node_mass = cfg.mass_kg / (nx * ny)
    node_radius = 0.18 * min(cfg.size_m[0] / (nx - 1), cfg.size_m[1] / (ny - 1))
    marker_z = node_radius + 0.0005
    marker_nodes = {cfg.node_index(uv): i for i, uv in enumerate(cfg.tissue_uv)}
    friction = _friction_attributes(cfg)
    for row in range(ny):
        for col in range(nx):
            x, y = cfg.node_rest_xy(col, row)
            name = node_name(col, row)
            body = world.add("body", name=name, pos=(x, y, 0))
            if not cfg.is_fixed(col, row):
                for axis_name, axis in (("x", (1, 0, 0)), ("y", (0, 1, 0))):
                    body.add(
                        "joint",
                        name=f"{name}_{axis_name}",
                        type="slide",
                        axis=axis,
                        damping=cfg.damping,
                        **friction,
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


def _friction_attributes(cfg: SceneConfig) -> dict[str, object]:
    """Joint attributes for dry friction of a node against the surface below (none for 0 N)."""
    if cfg.friction_n == 0.0:
        return {}
    # MuJoCo's friction loss is a soft constraint: under a steady load below the breakaway
    # force a joint still creeps, at a speed proportional to (1 - d) / (d b) (impedance d,
    # damping b). With MuJoCo's default solref/solimp a 1 px wrist move shifted the markers
    # 97 % as far as without friction; with the largest impedance MuJoCo accepts (0.9999) and
    # the shortest time constant its refsafe allows (two steps), they moved by < 0.001 px and
    # crept by about 0.001 px in 5 s: real stick-slip.
    return dict(
        frictionloss=cfg.friction_n,
        solreffriction=(2 * cfg.timestep, 1),
        solimpfriction=(0.9999, 0.9999, 0.001),
    )


def _add_springs(root: mjcf.RootElement, cfg: SceneConfig) -> None:
    """Structural and shear springs between neighbouring nodes (not between fixed ones), then
    the slack strain-stiffening tier springs of ``cfg.stiffening`` alongside them."""
    nx, ny = cfg.nodes
    spring = dict(stiffness=cfg.stiffness, width=0.0006, rgba=TISSUE_RGBA)
    pairs = []
    for row in range(ny):
        for col in range(nx):
            neighbours = [(col + 1, row), (col, row + 1), (col + 1, row + 1), (col - 1, row + 1)]
            for c2, r2 in neighbours:
                if not (0 <= c2 < nx and 0 <= r2 < ny):
                    continue
                if cfg.is_fixed(col, row) and cfg.is_fixed(c2, r2):
                    continue  # both ends fixed: the spring would do nothing
                tendon = root.tendon.add("spatial", name=f"s{col}_{row}_{c2}_{r2}", **spring)
                tendon.add("site", site=node_name(col, row))
                tendon.add("site", site=node_name(c2, r2))
                pairs.append(((col, row), (c2, r2)))
    # Springs across two cells resist a node passing between its neighbours, as bending
    # springs do in mass-spring cloth: a planar lattice pushed in its plane folds where real
    # tissue would wrinkle out of it, and these keep the large-workspace tasks unfolded.
    if cfg.bend_stiffness_factor > 0:
        bend = dict(spring, stiffness=cfg.bend_stiffness_factor * cfg.stiffness)
        for row in range(ny):
            for col in range(nx):
                for c2, r2 in (
                    (col + 2, row),
                    (col, row + 2),
                    (col + 2, row + 2),
                    (col - 2, row + 2),
                ):
                    if not (0 <= c2 < nx and 0 <= r2 < ny):
                        continue
                    if cfg.is_fixed(col, row) and cfg.is_fixed(c2, r2):
                        continue
                    tendon = root.tendon.add("spatial", name=f"b{col}_{row}_{c2}_{r2}", **bend)
                    tendon.add("site", site=node_name(col, row))
                    tendon.add("site", site=node_name(c2, r2))
    # A two-value springlength is MuJoCo's dead-band spring: no force while the length lies
    # within [low, high], a linear spring towards the nearer end outside it. Group 3 is hidden
    # by MuJoCo's default visual options: each tier lies exactly over its lattice spring.
    for k, (strain, factor) in enumerate(cfg.stiffening):
        for (col, row), (c2, r2) in pairs:
            x1, y1 = cfg.node_rest_xy(col, row)
            x2, y2 = cfg.node_rest_xy(c2, r2)
            rest = math.hypot(x2 - x1, y2 - y1)
            tendon = root.tendon.add(
                "spatial",
                name=f"s{col}_{row}_{c2}_{r2}_t{k}",
                stiffness=factor * cfg.stiffness,
                springlength=(rest * (1 - strain), rest * (1 + strain)),
                group=3,
                width=0.0006,
                rgba=TISSUE_RGBA,
            )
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
        if cfg.instrument_shafts:
            grip.add("geom", **_shaft_geom(cfg, i))
        # The jaws hold a small patch of nodes, not one node: a force on a single node of a
        # spring lattice pushes it between its neighbours (an inverted element) long before the
        # sheet around it moves.
        patch = [
            (col + dc, row + dr)
            for dr in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
            for dc in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
        ]
        for c2, r2 in patch:
            if is_boundary(c2, r2, cfg.nodes):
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


def shaft_axis(cfg: SceneConfig, arm: int) -> tuple[np.ndarray, np.ndarray]:
    """Arm ``arm``'s instrument shaft axis: its start, metres from the gripper's origin, and
    its unit direction (rising at ``shaft_elevation_deg``), both ``[3]``.

    Arms grasping the left half of the sheet enter from the left, the others from the right.
    """
    x, _ = cfg.node_rest_xy(*cfg.node_index(cfg.grasp_uv[arm]))
    side = -1.0 if x <= 0 else 1.0
    a = math.radians(cfg.shaft_elevation_deg)
    # The axis starts inside the gripper, low enough that the shaft's top surface stays 0.5 mm
    # under the wrist disc over the disc's whole radius: the blue disc stays the topmost thing
    # at the wrist and the tracker sees all of it, while the shaft hides the tissue beyond.
    r = cfg.shaft_radius_m
    z0 = cfg.wrist_height_m - r / math.cos(a) - cfg.wrist_radius_m * math.tan(a) - 0.0005
    return np.array([0.0, 0.0, z0]), np.array([side * math.cos(a), 0.0, math.sin(a)])


def _shaft_geom(cfg: SceneConfig, arm: int) -> dict[str, object]:
    """Attributes of arm ``arm``'s instrument shaft: a capsule along :func:`shaft_axis`
    (visual only: no contacts, no mass)."""
    start, direction = shaft_axis(cfg, arm)
    end = start + cfg.shaft_length_m * direction
    return dict(
        name=f"instrument{arm}",
        type="capsule",
        fromto=(*start.tolist(), *end.tolist()),
        size=(cfg.shaft_radius_m,),
        rgba=SHAFT_RGBA,
        contype=0,
        conaffinity=0,
        mass=0,
    )
