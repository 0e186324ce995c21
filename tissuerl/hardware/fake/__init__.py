"""The fake Raven: a real ROS node with the robot's topics, and the worlds its arms move.

Run the node as ``python -m tissuerl.hardware.fake`` (see ``--help``; ``--world sim`` puts the
simulated tissue behind it). What stands behind the node is a :class:`World`:
:class:`FakeWorld` (a kinematic toy) or :class:`SimWorld` (the MuJoCo tissue); both draw their
camera image with :func:`tissuerl.vision.synthetic.render_scene`.

Names load on first use (the node imports ``rospy``, the sim world MuJoCo).
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = ["FakeRaven", "FakeWorld", "FakeWorldConfig", "SimWorld", "World", "make_world"]

_WHERE = {
    "FakeRaven": "node",
    "make_world": "node",
    "FakeWorld": "kinematic_world",
    "FakeWorldConfig": "kinematic_world",
    "SimWorld": "sim_world",
    "World": "world",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
