"""The fake Raven: a real ROS node with the robot's topics, and the worlds its arms move.

Run the node as ``python -m tissuerl.hardware.fake`` (see ``--help``; ``--world sim`` puts the
simulated tissue behind it). What stands behind the node is a :class:`World`:
:class:`FakeWorld` (a kinematic toy) or :class:`SimWorld` (the MuJoCo tissue); both draw their
camera image with :func:`tissuerl.vision.synthetic.render_scene`. A 3-D task
(``--world sim --task tissue3d``) stands there as a :class:`StereoWorld`,
:class:`SimWorld3D`: arm x, y and z move the grippers, MuJoCo renders both stereo views.

Names load on first use (the node imports ``rospy``, the sim world MuJoCo).
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "FakeRaven",
    "FakeWorld",
    "FakeWorldConfig",
    "SimWorld",
    "SimWorld3D",
    "StereoWorld",
    "World",
    "make_world",
]

_WHERE = {
    "FakeRaven": "node",
    "make_world": "node",
    "FakeWorld": "kinematic_world",
    "FakeWorldConfig": "kinematic_world",
    "SimWorld": "sim_world",
    "SimWorld3D": "sim_world3d",
    "StereoWorld": "world",
    "World": "world",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
