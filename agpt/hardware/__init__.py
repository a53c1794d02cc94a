"""Device interfaces and drivers: the EG2-class gripper, the tactile board, the arm."""

from agpt.hardware.base import (
    ADC_MAX_COUNTS,
    N_TAXELS,
    UNITS_MAX,
    ArmPose,
    Gripper,
    GripperCommand,
    GripperState,
    GripperStatus,
    Pose,
    TactileFrame,
    TactileSensor,
)
from agpt.hardware.errors import (
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    FramingError,
    HardwareError,
    ModbusExceptionReply,
)
from agpt.hardware.factory import open_gripper

__all__ = [
    "ADC_MAX_COUNTS",
    "N_TAXELS",
    "UNITS_MAX",
    "ArmPose",
    "DeviceDisconnected",
    "DeviceFault",
    "DeviceTimeout",
    "FramingError",
    "Gripper",
    "GripperCommand",
    "GripperState",
    "GripperStatus",
    "HardwareError",
    "ModbusExceptionReply",
    "Pose",
    "TactileFrame",
    "TactileSensor",
    "open_gripper",
]
