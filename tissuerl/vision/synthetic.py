"""Synthetic marker frames with known ground truth, for tests, benchmarks and threshold tuning.

The look imitates the simulated scene: a dark grey background, a pink lattice of nodes and
springs, green tissue-point discs and blue wrist discs on grey grippers, all drawn
anti-aliased at sub-pixel centres, plus the image corruptions the tracker must survive.
:func:`render_scene` is the one scene renderer: the fake Raven's camera draws with it too.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "corrupt",
    "draw_disc",
    "draw_lattice",
    "draw_markers",
    "lattice_nodes",
    "render_scene",
]

_SHIFT = 4  # cv2 drawing with 4 fractional bits: centres on a 1/16 px grid
_ONE = 1 << _SHIFT

BACKGROUND_RGB = (50, 50, 52)
PINK_RGB = (226, 138, 160)
SPRING_RGB = (196, 112, 134)
GRIPPER_RGB = (128, 128, 128)
GREEN_RGB = (0, 255, 0)
BLUE_RGB = (0, 0, 255)


def _fixed(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]) * _ONE)), int(round(float(p[1]) * _ONE))


def draw_disc(
    image: np.ndarray, center: np.ndarray, radius: float, rgb: tuple[int, int, int]
) -> None:
    """Draws a filled anti-aliased disc in place at a sub-pixel ``(u, v)`` centre, pixels."""
    cv2.circle(image, _fixed(center), int(round(radius * _ONE)), rgb, -1, cv2.LINE_AA, _SHIFT)


def render_scene(
    tissue_px: np.ndarray,
    robot_px: np.ndarray,
    *,
    size: tuple[int, int] = (644, 482),
    tissue_radius: float = 6.0,
    robot_radius: float = 7.0,
    lattice: bool = True,
    rng: np.random.Generator | None = None,
    sheet_px: np.ndarray | None = None,
) -> np.ndarray:
    """Renders an RGB frame with markers at known centres.

    The one drawing of the scene for every synthetic image: the test frames here, and the
    camera of the fake Raven (:class:`~tissuerl.hardware.fake.FakeWorld`, and
    :class:`~tissuerl.hardware.fake.SimWorld` from the simulated state).

    Args:
        tissue_px: Tissue-point centres [P, 2], pixels ``(u, v)``; a NaN row is not drawn
            (an occluded marker).
        robot_px: Wrist centres [A, 2], pixels; a NaN row draws neither disc nor gripper.
        size: Frame ``(width, height)``, pixels.
        tissue_radius: Radius of a green disc, pixels.
        robot_radius: Radius of a blue disc, pixels.
        lattice: Draw the pink lattice of the tissue sheet (else bare background).
        rng: Jitters the default lattice's nodes; ``None`` draws a regular lattice.
        sheet_px: The lattice's nodes ``[rows, cols, 2]``, pixels (e.g. a simulator's);
            default: :func:`lattice_nodes` around the tissue points.

    Returns:
        An HxWx3 uint8 RGB frame.
    """
    width, height = size
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND_RGB
    tissue_px = np.asarray(tissue_px, np.float64).reshape(-1, 2)
    robot_px = np.asarray(robot_px, np.float64).reshape(-1, 2)
    if lattice:
        shown = tissue_px[np.isfinite(tissue_px).all(axis=1)]
        if sheet_px is None and len(shown):
            sheet_px = lattice_nodes(shown, rng=rng)
        if sheet_px is not None:
            draw_lattice(image, sheet_px)
    draw_markers(image, tissue_px, robot_px, tissue_radius=tissue_radius, robot_radius=robot_radius)
    return image


def draw_markers(
    image: np.ndarray,
    tissue_px: np.ndarray,
    robot_px: np.ndarray,
    *,
    tissue_radius: float = 6.0,
    robot_radius: float = 7.0,
) -> None:
    """Draws in place the grey grippers, blue wrist discs and green tissue discs.

    Rows with a NaN are skipped. Each wrist disc sits whole on its gripper jaw, so that its
    anti-aliased rim blends into one colour on every side and its centroid is its centre.

    Args:
        image: HxWx3 uint8 RGB frame.
        tissue_px: Tissue-point centres [P, 2], pixels.
        robot_px: Wrist centres [A, 2], pixels.
        tissue_radius: Radius of a green disc, pixels.
        robot_radius: Radius of a blue disc, pixels.
    """
    tissue_px = _finite(tissue_px)
    robot_px = _finite(robot_px)
    for p in robot_px:
        lo = _fixed(p - np.array([10.0, 18.0]))
        hi = _fixed(p + np.array([10.0, 10.0]))
        cv2.rectangle(image, lo, hi, GRIPPER_RGB, -1, cv2.LINE_AA, _SHIFT)
    for p in robot_px:
        draw_disc(image, p, robot_radius, BLUE_RGB)
    for p in tissue_px:
        draw_disc(image, p, tissue_radius, GREEN_RGB)


def lattice_nodes(
    tissue_px: np.ndarray,
    *,
    margin_px: float = 40.0,
    shape: tuple[int, int] = (7, 9),
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """A regular lattice ``[rows, cols, 2]`` over the tissue points' box grown by ``margin_px``.

    Args:
        tissue_px: Points [P, 2] to cover, pixels.
        margin_px: Growth of their bounding box on every side, pixels.
        shape: ``(rows, cols)`` nodes.
        rng: Adds Gaussian jitter of 2 px to every node; ``None``: none.
    """
    tissue_px = np.asarray(tissue_px, np.float64).reshape(-1, 2)
    lo = tissue_px.min(axis=0) - margin_px
    hi = tissue_px.max(axis=0) + margin_px
    nv, nu = shape
    nodes = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], nu), np.linspace(lo[1], hi[1], nv)), -1)
    if rng is not None:
        nodes = nodes + rng.normal(0.0, 2.0, nodes.shape)
    return nodes


def draw_lattice(image: np.ndarray, nodes: np.ndarray) -> None:
    """Draws in place a pink lattice: springs between neighbouring nodes, then the nodes.

    Args:
        image: HxWx3 uint8 RGB frame.
        nodes: Node centres ``[rows, cols, 2]``, pixels.
    """
    nv, nu = nodes.shape[:2]
    for j in range(nv):
        for i in range(nu):
            for jj, ii in ((j, i + 1), (j + 1, i)):
                if jj < nv and ii < nu:
                    a, b = _fixed(nodes[j, i]), _fixed(nodes[jj, ii])
                    cv2.line(image, a, b, SPRING_RGB, 2, cv2.LINE_AA, _SHIFT)
    for p in nodes.reshape(-1, 2):
        draw_disc(image, p, 4.0, PINK_RGB)


def _finite(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, np.float64).reshape(-1, 2)
    return points[np.isfinite(points).all(axis=1)]


def corrupt(
    image: np.ndarray,
    *,
    noise_std: float = 0.0,
    brightness: float = 1.0,
    blur: int = 0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Returns a corrupted copy: brightness scale, then ``blur`` x ``blur`` Gaussian blur,
    then Gaussian pixel noise with ``noise_std`` on the 0-255 scale, clipped to uint8."""
    out = image.astype(np.float32) * brightness
    if blur:
        out = cv2.GaussianBlur(out, (blur, blur), 0)
    if noise_std > 0:
        if rng is None:
            raise ValueError("corrupt(noise_std > 0) needs rng=np.random.default_rng(seed)")
        out = out + rng.normal(0.0, noise_std, out.shape).astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
