"""Pure control, no ROS: the uncalibrated visual servo and the safety checks of every increment.

Examples:
    >>> from tissuerl.hardware.control import RunLevel, SafetyLimits
    >>> SafetyLimits().max_step_um, RunLevel.PEDAL_DN.value
    (180.0, 3)
"""

from __future__ import annotations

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
    "ImageJacobian",
    "RunLevel",
    "SafetyInputs",
    "SafetyLimits",
    "SafetyMonitor",
    "ServoConfig",
    "ServoResult",
    "VisualServo",
    "WristMeasure",
    "max_fraction_inside",
]
