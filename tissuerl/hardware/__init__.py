"""The Raven II/IV over ROS 1: robot link, camera topic, visual servoing, safety, fake robot.

Subpackages, each depending only on those listed after it (``lint-imports`` checks it):

- :mod:`tissuerl.hardware.env`: the robot as a TorchRL env (:class:`RavenEnv`), demonstrations
  recorded on it and the examples' ROS backend (:func:`~tissuerl.hardware.env.make_ros_env`).
- :mod:`tissuerl.hardware.fake`: the fake Raven node (``python -m tissuerl.hardware.fake``)
  and the worlds behind it (:class:`World`: a kinematic toy, or the simulated tissue).
- :mod:`tissuerl.hardware.ros`: the ROS 1 side: message classes, the :class:`RavenLink`
  client, camera topic sources, bounded graph look-ups and the dry run.
- :mod:`tissuerl.hardware.control`: pure NumPy control: the visual servo and the safety checks.

Nothing here imports ``rospy`` at import time: names load from their submodules on first use
(rospy allows one node per process and is only importable under Debian's Python, so
``import tissuerl`` and ``import tissuerl.hardware`` must stay free of it). The flat module
paths of earlier releases (``tissuerl.hardware.robot``, ...) still import, with a
``DeprecationWarning`` (see :mod:`tissuerl.hardware._moved`).

Examples:
    >>> from tissuerl.hardware import SafetyLimits, SafetyMonitor  # no ROS needed
    >>> SafetyLimits().max_step_um
    180.0
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports
from tissuerl.hardware import _moved

__all__ = [
    "EXPECTED_MD5",
    "STATE_VERSIONS",
    "DryRunReport",
    "FAULT_CAUSES",
    "FakeWorld",
    "FakeWorldConfig",
    "FaultLimits",
    "Frame",
    "ImageEncodingError",
    "ImageJacobian",
    "MarkerTopicSource",
    "RavenCameraStale",
    "RavenConnectionError",
    "RavenEStopped",
    "RavenEnv",
    "RavenEnvConfig",
    "RavenFault",
    "RavenTrackingLost",
    "RavenLink",
    "RavenMessages",
    "RavenPedalTimeout",
    "RavenState",
    "RavenStateStale",
    "RavenTopics",
    "RavenTrackingLost",
    "RavenVersionError",
    "RosBackendConfig",
    "RosImageSource",
    "RunLevel",
    "SafetyEvent",
    "SafetyInputs",
    "SafetyLimits",
    "SafetyMonitor",
    "ServoConfig",
    "ServoResult",
    "SimWorld",
    "StereoTrackedCamera",
    "TrackedCamera",
    "VisualServo",
    "World",
    "decode_image",
    "dry_run",
    "load_raven_messages",
    "make_ros_env",
    "probe_publishers",
    "record_ros_demos",
    "run_dry",
]

_WHERE = {
    "ImageJacobian": "control.servo",
    "ServoConfig": "control.servo",
    "ServoResult": "control.servo",
    "VisualServo": "control.servo",
    "RunLevel": "control.safety",
    "SafetyInputs": "control.safety",
    "SafetyLimits": "control.safety",
    "SafetyMonitor": "control.safety",
    "EXPECTED_MD5": "ros.messages",
    "STATE_VERSIONS": "ros.messages",
    "RavenMessages": "ros.messages",
    "RavenState": "ros.messages",
    "load_raven_messages": "ros.messages",
    "probe_publishers": "ros.graph",
    "RavenConnectionError": "ros.link",
    "RavenLink": "ros.link",
    "RavenTopics": "ros.link",
    "RavenVersionError": "ros.link",
    "SafetyEvent": "ros.link",
    "Frame": "ros.camera",
    "ImageEncodingError": "ros.camera",
    "MarkerTopicSource": "ros.camera",
    "RosImageSource": "ros.camera",
    "decode_image": "ros.camera",
    "DryRunReport": "ros.dry_run",
    "dry_run": "ros.dry_run",
    "World": "fake.world",
    "FakeWorld": "fake.kinematic_world",
    "FakeWorldConfig": "fake.kinematic_world",
    "SimWorld": "fake.sim_world",
    "RavenEnv": "env.raven_env",
    "RavenEnvConfig": "env.raven_env",
    "StereoTrackedCamera": "env.tracked",
    "TrackedCamera": "env.tracked",
    "record_ros_demos": "env.demos",
    "RosBackendConfig": "env.config",
    "make_ros_env": "env.backend",
    "run_dry": "env.backend",
    "FAULT_CAUSES": "control.faults",
    "FaultLimits": "control.faults",
    "RavenCameraStale": "control.faults",
    "RavenEStopped": "control.faults",
    "RavenFault": "control.faults",
    "RavenPedalTimeout": "control.faults",
    "RavenStateStale": "control.faults",
    "RavenTrackingLost": "control.faults",
}

_moved.install()
__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
