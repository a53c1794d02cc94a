"""What both emulated grippers share: the device behind the protocol and the reply's timing.

:class:`GripperSlave` is the base of :class:`~agpt.hardware.emulated.modbus_slave.EG2ModbusSlave`
(Modbus RTU) and :class:`~agpt.hardware.emulated.eg2_4b_slave.EG2FrameSlave` (the framed
protocol). A reply leaves ``turnaround_s`` plus the wire time of request and reply after the
request came in, through an optional :class:`~agpt.hardware.emulated.faults.FaultInjector`, so
that a driver's time budget meets realistic latencies.
"""

from __future__ import annotations

import time

from agpt.hardware.base import Gripper
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.pty import PtyDevice
from agpt.hardware.profiles import DeviceProfile

#: A request that stays incomplete this long is dropped. Modbus says 3.5 character times (0.3 ms
#: at 115200); a pty under load delivers one write in pieces with far larger gaps, so the
#: emulators wait longer before they give up on an incomplete request.
FRAME_TIMEOUT_S = 0.02


class GripperSlave(PtyDevice):
    """A gripper protocol served on a pty in front of ``device`` (any Gripper)."""

    def __init__(
        self,
        device: Gripper,
        profile: DeviceProfile,
        slave_id: int,
        injector: FaultInjector | None,
        turnaround_s: float,
        baudrate: int | None,
    ) -> None:
        self.device = device
        self.profile = profile
        self.slave_id = slave_id
        self.injector = injector
        self.turnaround_s = turnaround_s
        self.baudrate = baudrate or profile.baudrate
        super().__init__()

    def _wait_until(self, t: float) -> None:
        """Wait until monotonic time ``t`` (or the stop)."""
        wait_s = t - time.monotonic()
        if wait_s > 0:
            self._stop.wait(wait_s)

    def _send(self, reply: bytes, t_rx: float, request_len: int) -> None:
        """Write ``reply`` to the request of ``request_len`` bytes that came in at ``t_rx``,
        once the turnaround and both wire times have passed (the injector may drop, delay or
        corrupt it)."""
        delay_s = self.turnaround_s + (request_len + len(reply)) * 10.0 / self.baudrate
        payload: bytes = reply
        if self.injector is not None:
            out = self.injector.process(reply)
            if out is None:
                return
            extra_s, payload = out
            delay_s += extra_s
        wait_s = t_rx + delay_s - time.monotonic()
        if wait_s > 0 and self._stop.wait(wait_s):
            return
        self._pty.write(payload)
