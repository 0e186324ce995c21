"""The robot behind the TorchRL contract, and the examples' ROS backend.

- :mod:`~tissuerl.hardware.env.raven_env`: :class:`RavenEnv`, the Raven as a TorchRL env with
  the observation and action contract of :class:`tissuerl.envs.TissueEnv` (or, for a 3-D
  task, of the stereo env in millimetres).
- :mod:`~tissuerl.hardware.env.tracked`: :class:`TrackedCamera` and
  :class:`StereoTrackedCamera`, a camera (or stereo pair) and its tracker as one measurement.
- :mod:`~tissuerl.hardware.env.demos`: demonstrations recorded on the robot by the scripted
  operator of :mod:`tissuerl.demos` (:func:`record_ros_demos`).
- :mod:`~tissuerl.hardware.env.backend`: :func:`make_ros_env` and :func:`run_dry`, configured
  by a :class:`RosBackendConfig` (:mod:`~tissuerl.hardware.env.config`;
  ``examples/ros_options.py`` turns command-line flags into it).

Names load on first use (torchrl and rospy are imported only then).
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "RavenEnv",
    "RavenEnvConfig",
    "RavenTrackingLost",
    "RosBackendConfig",
    "RosTaskEnv",
    "StereoTrackedCamera",
    "TrackedCamera",
    "drive_to",
    "initial_layout",
    "make_ros_env",
    "parse_workspace",
    "record_ros_demos",
    "run_dry",
]

_WHERE = {
    "RavenEnv": "raven_env",
    "RavenEnvConfig": "raven_env",
    "RavenTrackingLost": "raven_env",
    "StereoTrackedCamera": "tracked",
    "TrackedCamera": "tracked",
    "drive_to": "demos",
    "record_ros_demos": "demos",
    "RosBackendConfig": "config",
    "RosTaskEnv": "backend",
    "initial_layout": "backend",
    "make_ros_env": "backend",
    "parse_workspace": "config",
    "run_dry": "backend",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
