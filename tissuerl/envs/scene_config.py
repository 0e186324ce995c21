"""Parameters of the simulated tissue scene, and the lattice's naming and topology.

Kept apart from the MJCF builders (:mod:`tissuerl.envs.scene`, which re-exports these names) so
that the lattice and gripper builders can share them without importing each other.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

#: The sheet's four edges, all attached by default (the paper's scene).
EDGES = ("top", "bottom", "left", "right")

__all__ = ["EDGES", "SceneConfig", "is_boundary", "lattice_triangles", "node_name"]


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Physical and visual parameters of the tissue scene.

    Every variant field (stiffening, friction, camera pose, instrument shafts) defaults to the
    original scene: ``SceneConfig()`` builds the same model, byte for byte.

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
        stiffening: strain-stiffening tiers ``(strain, factor)``, dimensionless: every lattice
            spring of rest length L gets, per tier, a parallel spring of stiffness
            ``factor * stiffness`` that is slack for lengths within ``L (1 +- strain)`` and
            linear beyond, in tension and in compression. ``()``: linear springs. Each strain
            must lie in (0, 1). The springs are integrated explicitly, so keep
            ``1 + sum(factors)`` (times any inclusion factor) at about 5 or below at the
            default 5 ms step (a node's spring frequency times the step must stay below 2),
            or lower ``timestep``.
        friction_n: dry (Coulomb) friction force of each interior node against the surface the
            sheet rests on, N, applied per slide axis; 0 disables it.
        camera_yaw_deg: rotation of the top camera about its optical axis, degrees,
            counter-clockwise seen from above (the scene then appears turned clockwise).
        camera_xy_m: position of the top camera in the sheet plane, metres (world x, y).
        instrument_shafts: draw each gripper's instrument shaft, rising from the wrist out
            of the image; it hides what lies under it (render only: no physics).
        shaft_radius_m: radius of the instrument shafts, metres.
        shaft_length_m: length of the instrument shafts, metres.
        shaft_elevation_deg: angle of the shafts above the sheet plane, degrees.
        bend_stiffness_factor: stiffness of springs spanning two cells (along rows, columns
            and diagonals) relative to ``stiffness``; they keep nodes from passing between
            their neighbours under in-plane compression (0: none, the paper's lattice).
        fixed_edges: which edges of the sheet are attached (fixed nodes): any of ``"top"``,
            ``"bottom"``, ``"left"``, ``"right"``; the others are free, like a flap held
            along one side.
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
    # Soft tissue is strain-stiffening: its stress-strain curve is close to exponential
    # (Fung, "Biomechanics: Mechanical Properties of Living Tissues", 1993) because wavy
    # collagen fibres straighten and take load one after another as the strain grows
    # ("fibre recruitment"). Tiers of slack springs that engage at increasing strains are the
    # piecewise-linear version of that curve; e.g. ((0.1, 1.0), (0.2, 2.0)) doubles the
    # stiffness beyond 10 % strain and quadruples it beyond 20 %. The compression side of each
    # tier also resists the in-plane folding of lattice elements.
    stiffening: tuple[tuple[float, float], ...] = ()
    # Coulomb friction mu * m * g per node, the sheet lying flat on an organ or a table (an
    # assumed mu ~ 0.3-0.5 for tissue on a dry surface; a wet, lubricated one is far lower):
    # the default node's 0.35 kg / 169 = 2.1 g gives about 8 mN (0.4 * 2.1e-3 kg * 9.81 m/s^2).
    # MuJoCo's joint frictionloss acts on each slide joint separately, so this is box
    # (per-axis) friction, not an isotropic Coulomb cone: the breakaway force along a diagonal
    # is sqrt(2) times that along x or y.
    friction_n: float = 0.0
    # Zoom is fovy_deg / camera_height_m; these move and turn the endoscope-like top camera.
    camera_yaw_deg: float = 0.0
    camera_xy_m: tuple[float, float] = (0.0, 0.0)
    # Raven II and da Vinci instruments have 8 mm shafts (EndoWrist 8 mm; small ones 5 mm),
    # entering through ports well outside the field of view, typically at 30-60 degrees to
    # the tissue surface: 0.15 m at 35 degrees leaves the default image on either side.
    instrument_shafts: bool = False
    shaft_radius_m: float = 0.004
    shaft_length_m: float = 0.15
    shaft_elevation_deg: float = 35.0
    fixed_edges: tuple[str, ...] = EDGES
    bend_stiffness_factor: float = 0.0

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
        unknown = set(self.fixed_edges) - set(EDGES)
        if unknown:
            raise ValueError(
                f"SceneConfig.fixed_edges: unknown edges {sorted(unknown)}; use {EDGES}"
            )
        if not self.fixed_edges:
            raise ValueError("SceneConfig.fixed_edges: at least one edge must be attached")
        self._check_variants()

    def _check_variants(self) -> None:
        if self.bend_stiffness_factor < 0:
            raise ValueError("SceneConfig.bend_stiffness_factor must be >= 0")
        for tier in self.stiffening:
            if len(tier) != 2 or not (0.0 < tier[0] < 1.0 and tier[1] > 0.0):
                raise ValueError(
                    f"SceneConfig.stiffening tier {tier} must be (strain, factor) with strain in "
                    "(0, 1) and factor > 0, e.g. ((0.1, 1.0), (0.2, 2.0))"
                )
        if self.friction_n < 0:
            raise ValueError(f"SceneConfig.friction_n must be >= 0 N, got {self.friction_n}")
        if len(self.camera_xy_m) != 2:
            raise ValueError(f"SceneConfig.camera_xy_m must be (x, y), got {self.camera_xy_m}")
        for name in ("shaft_radius_m", "shaft_length_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"SceneConfig.{name} must be positive, got {getattr(self, name)}")
        if not 0.0 < self.shaft_elevation_deg < 90.0:
            raise ValueError(
                "SceneConfig.shaft_elevation_deg must lie in (0, 90) degrees, got "
                f"{self.shaft_elevation_deg}"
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

    @property
    def px_per_m(self) -> float:
        """Image scale on the sheet's plane, pixels per metre (the paper's camera: 3,480)."""
        focal = 0.5 * self.image_height / math.tan(math.radians(self.fovy_deg) / 2)
        return focal / self.camera_height_m

    @property
    def marker_area_scale(self) -> float:
        """How much larger (in area) a marker disc appears than in the paper's camera: the
        default tracker's blob-area limits follow it (``TrackerConfig.for_counts``)."""
        return (self.px_per_m / SceneConfig().px_per_m) ** 2

    def is_fixed(self, col: int, row: int) -> bool:
        """Whether lattice node (col, row) is attached (on one of the ``fixed_edges``)."""
        nx, ny = self.nodes
        on = {"left": col == 0, "right": col == nx - 1, "top": row == 0, "bottom": row == ny - 1}
        return any(on[edge] for edge in self.fixed_edges)

    def uv_to_xy(self, uv: tuple[float, float]) -> tuple[float, float]:
        """World position (metres) of a sheet fraction at rest, (0, 0) the top-left corner."""
        w, h = self.size_m
        return -w / 2 + w * uv[0], h / 2 - h * uv[1]


def node_name(col: int, row: int) -> str:
    """Name of the body (and site) of lattice node (col, row)."""
    return f"n{col}_{row}"


def is_boundary(col: int, row: int, nodes: tuple[int, int]) -> bool:
    """Whether lattice node (col, row) lies on the sheet's edge (fixed or free)."""
    nx, ny = nodes
    return col in (0, nx - 1) or row in (0, ny - 1)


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
