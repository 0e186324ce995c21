"""MJCF builder for the 3-D tissue scene: a sheet under gravity on a support, a stereo camera.

The sheet is the planar scene's lattice of point masses and spring tendons
(:mod:`tissuerl.envs.scene`), but every free node slides along x, y and z, gravity is on, and
the node spheres touch a support box (an organ or a table) whose top face is the sheet's rest
height. One edge is attached (fixed nodes, tissue attached to an organ); the opposite part
overhangs the support's edge and drapes over it. Springs across two cells resist bending so
that the sheet folds over the edge rather than crumpling.

Contacts: only between the node spheres and the support (node ``contype`` 1 against support
``conaffinity`` 1; nodes have ``conaffinity`` 0, so no self-collision); grippers, markers and
the floor have ``contype`` = ``conaffinity`` = 0. The grippers act through zero-length springs
only; :class:`~tissuerl.envs.sim3d.TissueSim3D` keeps them out of the support kinematically.

The stereo camera is two MuJoCo cameras ``"left"`` and ``"right"`` with parallel optical axes,
``stereo_baseline_m`` apart along the image x axis, ``camera_height_m`` above the support top.
With the defaults (f = 582 px, B = 8 mm, Z = 0.12 m) a point on the support has a disparity of
f B / Z = 38.8 px, and one pixel of disparity is Z^2 / (f B) = 3.1 mm of depth there: a marker
centroid good to 0.05 px gives its depth to ~0.15 mm.
"""

from __future__ import annotations

import math

from dm_control import mjcf

from tissuerl.envs.scene import BLUE, GREEN, GRIPPER_RGBA, TISSUE_RGBA, make_markers_emissive
from tissuerl.envs.scene3d_config import Scene3DConfig
from tissuerl.envs.scene_config import node_name

__all__ = ["STEREO_VIEWS", "Scene3DConfig", "build_scene3d", "camera_axes"]

#: The stereo camera's two views, in the order :class:`~tissuerl.envs.sim3d.TissueSim3D` keeps.
STEREO_VIEWS = ("left", "right")
SUPPORT_RGBA = (0.62, 0.36, 0.30, 1.0)  # liver-like brown-red: far from green and blue


def build_scene3d(cfg: Scene3DConfig) -> mjcf.RootElement:
    """Build the MJCF model of the 3-D tissue scene.

    Args:
        cfg: scene parameters.

    Returns:
        The dm_control MJCF root; compile it with ``mjcf.Physics.from_mjcf_model``.
    """
    root = mjcf.RootElement(model="tissue3d")
    _add_options(root, cfg)
    _add_support_and_cameras(root, cfg)
    marker_nodes = _add_nodes(root, cfg)
    _add_springs(root, cfg)
    _add_grippers(root, cfg, marker_nodes)
    make_markers_emissive(root)
    return root


def _add_options(root: mjcf.RootElement, cfg: Scene3DConfig) -> None:
    """Physics options and rendering quality."""
    root.compiler.angle = "radian"
    # Newton's solver converges in a few iterations on these ~100 small contacts; elliptic
    # friction cones would cost more for no visible difference on a sheet at rest.
    root.option.set_attributes(
        timestep=cfg.timestep, integrator="implicitfast", gravity=(0, 0, -9.81), cone="pyramidal"
    )
    getattr(root.visual, "global").set_attributes(
        offwidth=max(cfg.image_width, 640), offheight=max(cfg.image_height, 480)
    )
    # As in the planar scene: coarse tessellation keeps software rendering cheap. Spheres are
    # symmetric, so their colour centroids stay on the projections of their centres (to
    # ~(r / Z)^2 f tan(theta) ~ 0.04 px off axis, the perspective bias of a sphere's image).
    root.visual.quality.set_attributes(offsamples=4, numslices=12, numstacks=8)
    root.visual.headlight.set_attributes(ambient=(0.5, 0.5, 0.5), diffuse=(0.5, 0.5, 0.5))
    root.visual.map.znear = 0.01


def camera_axes(pitch_deg: float) -> tuple[float, ...]:
    """The stereo cameras' image x and y (up) axes in the world, tilted by ``pitch_deg`` about
    the baseline (world x); positive pitch looks towards +y. MuJoCo cameras look along their
    own -z, so zero pitch looks straight down."""
    if pitch_deg == 0.0:
        return (1, 0, 0, 0, 1, 0)
    c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    return (1, 0, 0, 0, c, s)


def _add_support_and_cameras(root: mjcf.RootElement, cfg: Scene3DConfig) -> None:
    """The support box, a floor far below it (looks only) and the two stereo cameras."""
    world = root.worldbody
    lo, hi = cfg.support_box
    centre = tuple((a + b) / 2 for a, b in zip(lo, hi, strict=True))
    half = tuple((b - a) / 2 for a, b in zip(lo, hi, strict=True))
    world.add(
        "geom",
        name="support",
        type="box",
        pos=centre,
        size=half,
        rgba=SUPPORT_RGBA,
        contype=0,
        conaffinity=1,
        friction=(cfg.friction, 0.005, 0.0001),
    )
    world.add(
        "geom",
        name="floor",
        type="plane",
        size=(0.5, 0.5, 0.01),
        pos=(0, 0, -cfg.support_depth_m),
        rgba=(0.16, 0.16, 0.17, 1),
        contype=0,
        conaffinity=0,
    )
    axes = camera_axes(cfg.camera_pitch_deg)
    for name, side in zip(STEREO_VIEWS, (-1.0, 1.0), strict=True):
        world.add(
            "camera",
            name=name,
            pos=(side * cfg.stereo_baseline_m / 2, 0.0, cfg.camera_height_m),
            fovy=cfg.fovy_deg,
            xyaxes=axes,
        )


def _add_nodes(root: mjcf.RootElement, cfg: Scene3DConfig) -> dict[tuple[int, int], int]:
    """The lattice's point masses and the green tissue markers; returns ``{(col, row): i}``."""
    nx, ny = cfg.nodes
    world = root.worldbody
    node_mass = cfg.mass_kg / (nx * ny)
    marker_nodes = {cfg.node_index(uv): i for i, uv in enumerate(cfg.tissue_uv)}
    if len(marker_nodes) != len(cfg.tissue_uv):
        raise ValueError(f"two tissue points fall on the same lattice node: {cfg.tissue_uv}")
    axes = (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))
    for row in range(ny):
        for col in range(nx):
            name = node_name(col, row)
            body = world.add("body", name=name, pos=cfg.node_rest_xyz(col, row))
            if not cfg.is_fixed(col, row):
                for axis_name, axis in axes:
                    body.add(
                        "joint",
                        name=f"{name}_{axis_name}",
                        type="slide",
                        axis=axis,
                        damping=cfg.damping,
                    )
            # Named elements: dm_control numbers unnamed ones by searching the whole tree.
            # Only free nodes can touch the support: a fixed node is welded to the world,
            # and MuJoCo never collides two geoms of the world.
            body.add(
                "geom",
                name=f"{name}_g",
                type="sphere",
                size=(cfg.node_radius_m,),
                mass=node_mass,
                rgba=TISSUE_RGBA,
                contype=1,
                conaffinity=0,
                condim=3,
                friction=(cfg.friction, 0.005, 0.0001),
            )
            body.add("site", name=name, size=(cfg.node_radius_m * 0.5,), rgba=(0, 0, 0, 0))
            if (col, row) in marker_nodes:
                i = marker_nodes[(col, row)]
                # A sphere looks round from both cameras, and its colour centroid is the
                # projection of its centre (see _add_options). It sits on the sheet's top
                # surface, a node radius above the node: there the springs, which meet at the
                # node's centre, pass under its silhouette even where the sheet slopes by up
                # to ~40 degrees, while centred on the node they hid slivers of it (1.3 px).
                body.add(
                    "geom",
                    name=f"tissue_marker{i}",
                    type="sphere",
                    size=(cfg.marker_radius_m,),
                    pos=(0, 0, cfg.node_radius_m),
                    rgba=GREEN,
                    contype=0,
                    conaffinity=0,
                    mass=0,
                )
                body.add(
                    "site",
                    name=f"tissue_point{i}",
                    pos=(0, 0, cfg.node_radius_m),
                    size=(0.001,),
                    rgba=(0, 0, 0, 0),
                )
    return marker_nodes


def _lattice_pairs(cfg: Scene3DConfig, span: int) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Node pairs ``span`` cells apart along rows, columns and both diagonals (not between
    two fixed nodes: such a spring would do nothing)."""
    nx, ny = cfg.nodes
    pairs = []
    for row in range(ny):
        for col in range(nx):
            for dc, dr in ((span, 0), (0, span), (span, span), (-span, span)):
                c2, r2 = col + dc, row + dr
                if not (0 <= c2 < nx and 0 <= r2 < ny):
                    continue
                if cfg.is_fixed(col, row) and cfg.is_fixed(c2, r2):
                    continue
                pairs.append(((col, row), (c2, r2)))
    return pairs


def _add_springs(root: mjcf.RootElement, cfg: Scene3DConfig) -> None:
    """Structural and shear springs between neighbours, then bending springs across two cells.

    In a planar lattice the two-cell springs resist in-plane folding; out of the plane they
    resist a node buckling between its neighbours (a crease one cell wide), so the sheet
    bends over the support's edge in a smooth drape instead of crumpling into a zig-zag.
    """
    spring = dict(stiffness=cfg.stiffness, width=0.0005, rgba=TISSUE_RGBA)
    tiers = [("s", 1, spring)]
    if cfg.bend_stiffness_factor > 0:
        bend = dict(spring, stiffness=cfg.bend_stiffness_factor * cfg.stiffness, group=3)
        tiers.append(("b", 2, bend))  # group 3: hidden by default, so the images stay clean
    for prefix, span, attributes in tiers:
        for (col, row), (c2, r2) in _lattice_pairs(cfg, span):
            tendon = root.tendon.add("spatial", name=f"{prefix}{col}_{row}_{c2}_{r2}", **attributes)
            tendon.add("site", site=node_name(col, row))
            tendon.add("site", site=node_name(c2, r2))


def _add_grippers(
    root: mjcf.RootElement, cfg: Scene3DConfig, marker_nodes: dict[tuple[int, int], int]
) -> None:
    """Mocap grippers with blue wrist spheres, each holding a patch of nodes by springs.

    A gripper's origin is its jaws, at the height of the nodes it holds; its body is a grey
    cylinder up to the wrist sphere, ``wrist_height_m`` above.
    """
    world = root.worldbody
    nx, ny = cfg.nodes
    grasp_nodes = [cfg.node_index(uv) for uv in cfg.grasp_uv]
    if len(set(grasp_nodes)) != len(grasp_nodes) or set(grasp_nodes) & set(marker_nodes):
        raise ValueError("grasp points must be distinct lattice nodes that carry no marker")
    for i, (col, row) in enumerate(grasp_nodes):
        x, y, z = cfg.node_rest_xyz(col, row)
        grip = world.add("body", name=f"gripper{i}", mocap=True, pos=(x, y, z))
        grip.add(
            "geom",
            name=f"gripper{i}_g",
            type="cylinder",
            size=(cfg.jaw_radius_m, cfg.wrist_height_m / 2),
            pos=(0, 0, cfg.wrist_height_m / 2),
            rgba=GRIPPER_RGBA,
            contype=0,
            conaffinity=0,
        )
        grip.add(
            "geom",
            name=f"wrist_marker{i}",
            type="sphere",
            size=(cfg.wrist_radius_m,),
            pos=(0, 0, cfg.wrist_height_m),
            rgba=BLUE,
            contype=0,
            conaffinity=0,
        )
        grip.add(
            "site",
            name=f"wrist{i}",
            pos=(0, 0, cfg.wrist_height_m),
            size=(0.001,),
            rgba=(0, 0, 0, 0),
        )
        # The jaws hold a patch, not one node: a force on a single node of a spring lattice
        # pulls it out of the sheet (a spike) long before the sheet around it follows.
        patch = [
            (col + dc, row + dr)
            for dr in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
            for dc in range(-cfg.grasp_patch, cfg.grasp_patch + 1)
        ]
        for c2, r2 in patch:
            if not (0 <= c2 < nx and 0 <= r2 < ny) or cfg.is_fixed(c2, r2):
                raise ValueError(
                    f"grasp point {cfg.grasp_uv[i]}: its patch of nodes must lie on the sheet, "
                    "off the fixed edges; move it inwards or lower grasp_patch"
                )
            x2, y2, _ = cfg.node_rest_xyz(c2, r2)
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
