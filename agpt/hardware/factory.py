"""One way to open either gripper: :func:`open_gripper` picks the driver from the profile."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agpt.hardware.base import Gripper
from agpt.hardware.profiles import (
    DeviceProfile,
    FramedGripperProfile,
    ModbusGripperProfile,
    get_profile,
)

if TYPE_CHECKING:
    from agpt.hardware.eg2 import EG2Config


def open_gripper(
    port: str | Any,
    profile: str | DeviceProfile = "eg2-4b1",
    slave_id: int = 1,
    baudrate: int = 115200,
    *,
    config: EG2Config | None = None,
    connect: bool = True,
) -> Gripper:
    """The gripper on ``port`` behind the :class:`~agpt.hardware.base.Gripper` contract.

    ``profile`` is a name (``"eg2-4b1"``: the EG2-4B1's framed protocol; ``"eg2-4c2"``: Modbus RTU)
    or a profile object (e.g. ``dataclasses.replace(EG2_4B1, max_force_n=...)``). ``config`` is
    the drivers' shared timing (:class:`~agpt.hardware.eg2.EG2Config`). With ``connect`` (the
    default) the port is opened and the device asked for its state before this returns; a
    ``HardwareError`` says it did not answer.
    """
    p = get_profile(profile) if isinstance(profile, str) else profile
    gripper: Gripper
    if isinstance(p, FramedGripperProfile):
        from agpt.hardware.eg2_4b import EG2FrameGripper

        gripper = EG2FrameGripper(port, slave_id, baudrate, profile=p, config=config)
    elif isinstance(p, ModbusGripperProfile):
        from agpt.hardware.eg2 import EG2Gripper

        gripper = EG2Gripper(port, slave_id, baudrate, profile=p, config=config)
    else:
        raise ValueError(f"profile {p.name!r}: no driver for protocol {p.protocol!r}")
    if connect:
        gripper.connect()
    return gripper
