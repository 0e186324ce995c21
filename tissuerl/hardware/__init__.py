"""The Raven II/IV over ROS 1: robot link, camera topic, visual servoing, safety, fake robot.

Nothing here imports ``rospy`` at import time: names load from their submodules on first use
(rospy allows one node per process and is only importable under Debian's Python, so
``import tissuerl`` and ``import tissuerl.hardware`` must stay free of it).

Examples:
    >>> from tissuerl.hardware import SafetyLimits, SafetyMonitor  # no ROS needed
    >>> SafetyLimits().max_step_um
    180.0
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "DryRunReport",
    "EXPECTED_MD5",
    "STATE_VERSIONS",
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
    "RavenLink",
    "RavenMessages",
    "RavenPedalTimeout",
    "RavenState",
    "RavenStateStale",
    "RavenTopics",
    "RavenTrackingLost",
    "RavenVersionError",
    "RosImageSource",
    "RunLevel",
    "SafetyEvent",
    "SafetyInputs",
    "SimWorld",
    "TrackedCamera",
    "SafetyLimits",
    "SafetyMonitor",
    "ServoConfig",
    "ServoResult",
    "VisualServo",
    "decode_image",
    "dry_run",
    "load_raven_messages",
    "probe_publishers",
]

_WHERE = {
    "DryRunReport": "dry_run",
    "dry_run": "dry_run",
    "EXPECTED_MD5": "messages",
    "STATE_VERSIONS": "messages",
    "RavenMessages": "messages",
    "RavenState": "messages",
    "RunLevel": "messages",
    "load_raven_messages": "messages",
    "FakeWorld": "fake_world",
    "FakeWorldConfig": "fake_world",
    "Frame": "camera",
    "ImageEncodingError": "camera",
    "MarkerTopicSource": "camera",
    "RosImageSource": "camera",
    "decode_image": "camera",
    "ImageJacobian": "servo",
    "ServoConfig": "servo",
    "ServoResult": "servo",
    "VisualServo": "servo",
    "RavenConnectionError": "robot",
    "RavenLink": "robot",
    "RavenTopics": "robot",
    "RavenVersionError": "robot",
    "SafetyEvent": "robot",
    "SafetyInputs": "safety",
    "SafetyLimits": "safety",
    "SafetyMonitor": "safety",
    "probe_publishers": "graph",
    "RavenEnv": "raven_env",
    "RavenEnvConfig": "raven_env",
    "TrackedCamera": "raven_env",
    "SimWorld": "sim_world",
    "FAULT_CAUSES": "faults",
    "FaultLimits": "faults",
    "RavenCameraStale": "faults",
    "RavenEStopped": "faults",
    "RavenFault": "faults",
    "RavenPedalTimeout": "faults",
    "RavenStateStale": "faults",
    "RavenTrackingLost": "faults",
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'tissuerl.hardware' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"tissuerl.hardware.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
