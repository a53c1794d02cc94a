"""Emulated devices on pseudo-terminals: the real driver code path without hardware.

* :class:`EG2ModbusSlave` -- an EG2 Modbus RTU slave driven by any ``Gripper``.
* :class:`TactileBoardEmulator` -- the tactile board streaming frames from any ``TactileSensor``.
* :class:`FaultInjector` -- CRC corruption, dropped bytes, truncation, delays, silence, garbage
  bursts and latched device fault codes, for both emulators and for :class:`PtyBridge`.
* :class:`KinematicGripper`, :class:`SyntheticTactile` -- the emulators' stand-alone device model
  for tests (not the simulator; ``agpt.sim`` plugs in through the same interfaces).

The MuJoCo simulator in real time behind these emulators is :mod:`agpt.rigs.sim_rig`
(``agpt-emulate``): it sits above both this package and the simulator, so nothing here imports it.
"""

from agpt.hardware.emulated.faults import FaultConfig, FaultEvent, FaultInjector
from agpt.hardware.emulated.modbus_slave import (
    EG2ModbusSlave,
    RegisterWrite,
    modbus_crc16,
    rtu_frame,
)
from agpt.hardware.emulated.model import KinematicGripper, KinematicGripperParams, SyntheticTactile
from agpt.hardware.emulated.pty import PtyBridge, PtyPair
from agpt.hardware.emulated.tactile_board import TactileBoardEmulator

__all__ = [
    "EG2ModbusSlave",
    "FaultConfig",
    "FaultEvent",
    "FaultInjector",
    "KinematicGripper",
    "KinematicGripperParams",
    "PtyBridge",
    "PtyPair",
    "RegisterWrite",
    "SyntheticTactile",
    "TactileBoardEmulator",
    "modbus_crc16",
    "rtu_frame",
]
