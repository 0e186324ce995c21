"""The world the fake Raven moves: arm positions in microns -> wrists, tissue points, camera image.

A kinematic stand-in for the simulated tissue: each wrist's image position is a fixed affine map
of its arm's position (each arm in its own base frame, so the two maps differ, as on the robot),
and each tissue point moves as a fixed linear blend of the wrist displacements (a reachable,
learnable toy of the tissue). The image is drawn by
:func:`tissuerl.vision.synthetic.render_scene` (dark grey background, green tissue-point discs,
blue wrist discs on grey grippers) at sub-pixel positions, so a tracker's centroids match
:meth:`FakeWorld.markers`.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from tissuerl.hardware.fake.world import hide_markers, marker_names
from tissuerl.vision.synthetic import render_scene

__all__ = ["FakeWorld", "FakeWorldConfig"]


def _default_maps() -> tuple[tuple[tuple[float, ...], ...], ...]:
    # pixels per micron; about 125 microns per pixel. Arm 1's base frame is mirrored in x.
    return (
        ((0.0080, 0.0006, 0.0010), (0.0005, -0.0080, 0.0015)),
        ((-0.0079, 0.0004, -0.0010), (0.0006, -0.0081, 0.0015)),
    )


@dataclass(frozen=True)
class FakeWorldConfig:
    """Geometry of the fake world.

    Args:
        image_width: pixels.
        image_height: pixels.
        home_um: each arm's starting position, microns ``[A][3]``.
        home_px: each wrist's image position at home, pixels ``[A][2]``.
        px_per_um: each arm's image Jacobian, pixels per micron ``[A][2][3]``.
        tissue_rest_px: tissue points at rest, pixels ``[P][2]``.
        coupling: tissue-point displacement per wrist displacement ``[P][A]``.
    """

    image_width: int = 644
    image_height: int = 482
    home_um: tuple[tuple[float, ...], ...] = ((-30_000.0, 12_000.0, -80_000.0),) * 2
    home_px: tuple[tuple[float, ...], ...] = ((222.0, 300.0), (422.0, 300.0))
    px_per_um: tuple = field(default_factory=_default_maps)
    tissue_rest_px: tuple[tuple[float, ...], ...] = (
        (272.0, 210.0),
        (372.0, 210.0),
        (272.0, 262.0),
        (372.0, 262.0),
    )
    coupling: tuple[tuple[float, ...], ...] = ((0.6, 0.1), (0.1, 0.6), (0.45, 0.2), (0.2, 0.45))


class FakeWorld:
    """Maps arm positions (microns) to marker pixels and renders the camera image; a World.

    Args:
        config: the geometry.

    Examples:
        >>> world = FakeWorld()
        >>> world.wrist_px(world.home_um).tolist()
        [[222.0, 300.0], [422.0, 300.0]]
    """

    def __init__(self, config: FakeWorldConfig | None = None) -> None:
        self.config = config or FakeWorldConfig()
        cfg = self.config
        self.home_um = np.asarray(cfg.home_um, dtype=np.float64)
        self.home_px = np.asarray(cfg.home_px, dtype=np.float64)
        self.px_per_um = np.asarray(cfg.px_per_um, dtype=np.float64)
        self.tissue_rest_px = np.asarray(cfg.tissue_rest_px, dtype=np.float64)
        self.coupling = np.asarray(cfg.coupling, dtype=np.float64)
        self.num_arms = len(self.home_um)
        self.num_points = len(self.tissue_rest_px)

    def wrist_px(self, pos_um: np.ndarray) -> np.ndarray:
        """Wrist pixels ``[A, 2]`` for arm positions ``[A, 3]`` microns."""
        d = np.asarray(pos_um, dtype=np.float64) - self.home_um
        return self.home_px + np.einsum("aij,aj->ai", self.px_per_um, d)

    def tissue_px(self, wrist_px: np.ndarray) -> np.ndarray:
        """Tissue-point pixels ``[P, 2]`` for wrist pixels ``[A, 2]``."""
        return self.tissue_rest_px + self.coupling @ (np.asarray(wrist_px) - self.home_px)

    def markers(self, pos_um: np.ndarray, occluded: Collection[str] = ()) -> np.ndarray:
        """Ground-truth markers: wrists then tissue points, pixels ``[A + P, 2]``, NaN if occluded.

        Marker names are ``wrist0``, ``wrist1``, ..., ``tissue0``, ``tissue1``, ...
        """
        wrists = self.wrist_px(pos_um)
        return hide_markers(
            np.concatenate([wrists, self.tissue_px(wrists)]), self.marker_names(), occluded
        )

    def advance(self, pos_um: np.ndarray, dt_s: float) -> None:
        """Nothing to integrate: this world is kinematic (the sim world steps physics here)."""

    def marker_names(self) -> list[str]:
        """Names of the markers in the order of :meth:`markers`."""
        return marker_names(self.num_arms, self.num_points)

    def render(self, pos_um: np.ndarray, occluded: Collection[str] = ()) -> np.ndarray:
        """Camera image, RGB uint8 ``[H, W, 3]``; occluded markers are not drawn."""
        shown = self.markers(pos_um, occluded)
        # No lattice: the toy's tissue points are nodes of no sheet, and springs crossing a
        # disc's rim would bias its centroid (0.096 px at most over 40 random poses, against
        # 0.057 px on the bare background).
        return render_scene(
            shown[self.num_arms :],
            shown[: self.num_arms],
            size=(self.config.image_width, self.config.image_height),
            lattice=False,
        )

    def close(self) -> None:
        """Nothing to free."""
