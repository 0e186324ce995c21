"""Synthetic marker frames with known ground truth, for tests, benchmarks and threshold tuning.

The look imitates the simulated scene: a dark grey background, a pink lattice of nodes and
springs, green tissue-point discs and blue wrist discs on grey grippers, all drawn
anti-aliased at sub-pixel centres, plus the image corruptions the tracker must survive.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["corrupt", "draw_disc", "render_scene"]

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
) -> np.ndarray:
    """Renders an RGB frame with markers at known centres.

    Args:
        tissue_px: Tissue-point centres [P, 2], pixels ``(u, v)``.
        robot_px: Wrist centres [A, 2], pixels.
        size: Frame ``(width, height)``, pixels.
        tissue_radius: Radius of a green disc, pixels.
        robot_radius: Radius of a blue disc, pixels.
        lattice: Draw the pink lattice around the tissue points (else bare background).
        rng: Jitters the lattice nodes; ``None`` draws a regular lattice.

    Returns:
        An HxWx3 uint8 RGB frame.
    """
    width, height = size
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND_RGB
    tissue_px = np.asarray(tissue_px, np.float64).reshape(-1, 2)
    robot_px = np.asarray(robot_px, np.float64).reshape(-1, 2)
    if lattice:
        _draw_lattice(image, tissue_px, rng)
    for p in robot_px:
        # A grey gripper jaw under each wrist marker, so blue sits on grey like in the render.
        lo = _fixed(p - np.array([10.0, 18.0]))
        hi = _fixed(p + np.array([10.0, 10.0]))
        cv2.rectangle(image, lo, hi, GRIPPER_RGB, -1, cv2.LINE_AA, _SHIFT)
    for p in robot_px:
        draw_disc(image, p, robot_radius, BLUE_RGB)
    for p in tissue_px:
        draw_disc(image, p, tissue_radius, GREEN_RGB)
    return image


def _draw_lattice(image: np.ndarray, tissue_px: np.ndarray, rng: np.random.Generator | None):
    lo = tissue_px.min(axis=0) - 40.0
    hi = tissue_px.max(axis=0) + 40.0
    nu, nv = 9, 7
    us = np.linspace(lo[0], hi[0], nu)
    vs = np.linspace(lo[1], hi[1], nv)
    nodes = np.stack(np.meshgrid(us, vs), axis=-1)  # [nv, nu, 2]
    if rng is not None:
        nodes = nodes + rng.normal(0.0, 2.0, nodes.shape)
    for j in range(nv):
        for i in range(nu):
            if i + 1 < nu:
                cv2.line(
                    image,
                    _fixed(nodes[j, i]),
                    _fixed(nodes[j, i + 1]),
                    SPRING_RGB,
                    2,
                    cv2.LINE_AA,
                    _SHIFT,
                )
            if j + 1 < nv:
                cv2.line(
                    image,
                    _fixed(nodes[j, i]),
                    _fixed(nodes[j + 1, i]),
                    SPRING_RGB,
                    2,
                    cv2.LINE_AA,
                    _SHIFT,
                )
    for p in nodes.reshape(-1, 2):
        draw_disc(image, p, 4.0, PINK_RGB)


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
