"""What stands behind the fake Raven: a world that its arms move and its camera sees.

The node (:mod:`tissuerl.hardware.fake.node`) needs only this :class:`World` protocol; the
kinematic toy :class:`~tissuerl.hardware.fake.kinematic_world.FakeWorld` and the simulated
tissue :class:`~tissuerl.hardware.fake.sim_world.SimWorld` implement it, and another simulator
can stand in by implementing it too. Markers are named ``wrist0``, ``wrist1``, ...,
``tissue0``, ``tissue1``, ... (:func:`marker_names`), wrists first.

A world seen by a stereo camera is a :class:`StereoWorld` instead (the 3-D tissue,
:class:`~tissuerl.hardware.fake.sim_world3d.SimWorld3D`): the same protocol with markers in
millimetres in the left camera's frame and two renders, one per view; the node publishes
both views with the same stamp.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["StereoWorld", "World", "hide_markers", "marker_names"]


class _ArmWorld(Protocol):
    """What every world has, whatever its camera: arms in microns, physics, marker names.

    Attributes:
        home_um: each arm's starting position, microns ``[A, 3]``.
        num_arms: ``A``.
        num_points: tissue points ``P``.
    """

    home_um: np.ndarray
    num_arms: int
    num_points: int

    def advance(self, pos_um: np.ndarray, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass with the arms moving to ``pos_um`` (physics, if any)."""
        ...

    def marker_names(self) -> list[str]:
        """Names of the markers in the order of ``markers``."""
        ...

    def close(self) -> None:
        """Free what the world holds (threads, renderers)."""
        ...


@runtime_checkable
class World(_ArmWorld, Protocol):
    """Arm positions (microns, each arm in its own base frame) in; markers and images out."""

    def wrist_px(self, pos_um: np.ndarray) -> np.ndarray:
        """Where the wrists are (or will be, once settled) at ``pos_um``, pixels ``[A, 2]``."""
        ...

    def markers(self, pos_um: np.ndarray, occluded: Collection[str] = ()) -> np.ndarray:
        """Wrists then tissue points, pixels ``[A + P, 2]``, NaN where ``occluded``."""
        ...

    def render(self, pos_um: np.ndarray, occluded: Collection[str] = ()) -> np.ndarray:
        """The camera image, RGB uint8 ``[H, W, 3]``; ``occluded`` markers are not drawn."""
        ...


@runtime_checkable
class StereoWorld(_ArmWorld, Protocol):
    """A :class:`World` seen by a stereo camera: positions in millimetres, two views.

    Markers and wrists are millimetres ``(x, y, z)`` in the left camera's OpenCV frame
    (:data:`tissuerl.frames.CAMERA`). A world whose ``advance_by_clock`` is True is
    advanced by the wall-clock time between camera frames (its renders are slower than the
    camera rate; its physics must keep real time).
    """

    def wrist_mm(self, pos_um: np.ndarray) -> np.ndarray:
        """Where the wrists are (or will be, once settled) at ``pos_um``, mm ``[A, 3]``."""
        ...

    def markers(self, pos_um: np.ndarray, occluded: Collection[str] = ()) -> np.ndarray:
        """Wrists then tissue points, mm ``[A + P, 3]``, NaN where ``occluded``."""
        ...

    def render_pair(
        self, pos_um: np.ndarray, occluded: Collection[str] = ()
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ``(left, right)`` views, RGB uint8 ``[H, W, 3]`` each, taken at one instant."""
        ...


def marker_names(num_arms: int, num_points: int) -> list[str]:
    """``["wrist0", ..., "tissue0", ...]``: the names of ``A`` wrists then ``P`` tissue points."""
    return [f"wrist{a}" for a in range(num_arms)] + [f"tissue{p}" for p in range(num_points)]


def hide_markers(markers: np.ndarray, names: list[str], occluded: Collection[str]) -> np.ndarray:
    """``markers`` ``[N, 2]`` with the rows named in ``occluded`` set to NaN (a copy)."""
    out = np.array(markers, dtype=np.float64)
    out[[name in occluded for name in names]] = np.nan
    return out
