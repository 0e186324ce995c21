"""Pure control, no ROS: the uncalibrated visual servo, the safety checks of every increment,
and the faults that stop a run.

Examples:
    >>> from tissuerl.hardware.control import RunLevel, SafetyLimits
    >>> SafetyLimits().max_step_um, RunLevel.PEDAL_DN.value
    (180.0, 3)
"""

from __future__ import annotations

from tissuerl.hardware.control.faults import (
    FAULT_CAUSES,
    FaultLimits,
    RavenCameraStale,
    RavenEStopped,
    RavenFault,
    RavenPedalTimeout,
    RavenStateStale,
    RavenTrackingLost,
    robot_fault,
)
from tissuerl.hardware.control.safety import (
    RunLevel,
    SafetyInputs,
    SafetyLimits,
    SafetyMonitor,
    max_fraction_inside,
)
from tissuerl.hardware.control.servo import (
    ImageJacobian,
    ServoConfig,
    ServoResult,
    VisualServo,
    WristMeasure,
)

__all__ = [
    "FAULT_CAUSES",
    "FaultLimits",
    "ImageJacobian",
    "RavenCameraStale",
    "RavenEStopped",
    "RavenFault",
    "RavenPedalTimeout",
    "RavenStateStale",
    "RavenTrackingLost",
    "RunLevel",
    "SafetyInputs",
    "SafetyLimits",
    "SafetyMonitor",
    "ServoConfig",
    "ServoResult",
    "VisualServo",
    "WristMeasure",
    "max_fraction_inside",
    "robot_fault",
]
