"""An emulated EG2-4B1 on a pseudo-terminal: its framed serial protocol, driven by any Gripper.

The counterpart of :class:`~agpt.hardware.emulated.modbus_slave.EG2ModbusSlave` for the profile
``eg2-4b1`` (:class:`~agpt.hardware.profiles.FramedGripperProfile`). Requests are scanned out of
the byte stream with :class:`~agpt.hardware.eg2_frame.FrameScanner` (foreign bytes skipped, bad
sums dropped silently, other ids ignored); replies leave after ``turnaround_s`` plus the wire time
of request and reply, through an optional :class:`FaultInjector`.

What each command does to the device behind it (``device``: the simulator, the kinematic model):

* close (0x10) / close-and-hold (0x18) ``speed, force`` -> ``device.command(min limit, speed,
  force)``: close until the force threshold stops the fingers on the object;
* open (0x11) ``speed`` -> ``device.command(max limit, speed, seek_force)``;
* seek (0x54) ``opening`` -> ``device.command(opening, seek_speed, seek_force)``, the opening kept
  inside the limits;
* stop (0x16) -> ``device.stop()``; set / read limits (0x12 / 0x13); save (0x01) acknowledged;
  set id (0x04) takes effect after the reply;
* run state (0x41), force read (0x14), opening (0xD9) from ``device.read_state()``.

Action replies carry 1 (accepted) or 0 (refused): a value outside the profile's range, a data
length that does not fit the command, a latched fault (motion only), or a device that raised.
Unknown commands get no reply. The assumptions behind these choices are listed in
docs/hardware.md (the EG2-4B device checklist); the 0x10/0x18 difference is not modelled.
"""

from __future__ import annotations

import struct
import time
from collections import Counter, deque
from dataclasses import dataclass

from agpt.hardware.base import Gripper, GripperCommand
from agpt.hardware.eg2_frame import REQUEST_HEADER, Frame, FrameScanner, encode_reply
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.gripper_slave import FRAME_TIMEOUT_S, GripperSlave
from agpt.hardware.errors import HardwareError
from agpt.hardware.profiles import EG2_4B1, FramedGripperProfile


@dataclass(slots=True)
class FrameSlaveStats:
    requests: int = 0  # well-formed requests for our id
    replies: int = 0  # replies sent (before fault injection)
    refusals: int = 0  # action replies with 0 (refused)
    crc_errors: int = 0  # candidate frames dropped for a bad sum (named as the Modbus slave's)
    incomplete: int = 0  # partial requests dropped at the frame timeout
    other_slave: int = 0  # requests for another id (ignored)
    unknown: int = 0  # unknown commands (no reply)


@dataclass(frozen=True, slots=True)
class FrameCommand:
    """One action request the device executed or refused (for tests and run reports)."""

    t_s: float  # time.monotonic()
    cmd: int
    data: bytes
    accepted: bool
    #: What reached the device behind the slave (None: nothing, e.g. stop or a refusal).
    command: GripperCommand | None = None


class EG2FrameSlave(GripperSlave):
    """The EG2-4B1 protocol served on a pty; ``path`` is what the driver opens."""

    profile: FramedGripperProfile
    thread_name = "eg2-4b-slave"

    def __init__(
        self,
        device: Gripper,
        profile: FramedGripperProfile = EG2_4B1,
        slave_id: int = 1,
        *,
        injector: FaultInjector | None = None,
        turnaround_s: float = 0.001,
        baudrate: int | None = None,
    ) -> None:
        super().__init__(device, profile, slave_id, injector, turnaround_s, baudrate)
        self.stats = FrameSlaveStats()
        #: Command codes served, for coverage tests.
        self.accesses: Counter[int] = Counter()
        #: Every action request (accepted or refused), newest last (bounded).
        self.command_log: deque[FrameCommand] = deque(maxlen=100_000)
        self.limits = (profile.units_max, 0)  # (max, min) opening
        self._force_setpoint = 0
        self._scanner = FrameScanner(REQUEST_HEADER)

    # -- lifecycle --

    def power_cycle(self) -> None:
        """What clears a latched fault on this protocol (no clear command is known)."""
        if self.injector is not None:
            self.injector.clear_device_fault()
        self.device.clear_error()

    def motion_commands(self) -> list[tuple[float, GripperCommand]]:
        """Every accepted motion request as (time.monotonic(), what reached the device)."""
        return [(c.t_s, c.command) for c in list(self.command_log) if c.command is not None]

    # -- the wire --

    def _run(self) -> None:
        scanner = self._scanner
        last_rx = time.monotonic()
        while not self._stop.is_set():
            data = self._pty.read(0.01)
            now = time.monotonic()
            if not data:
                if scanner.pending and now - last_rx > FRAME_TIMEOUT_S:
                    self.stats.incomplete += 1
                    scanner.clear()
                continue
            last_rx = now
            before = scanner.stats.sum_errors
            frames = scanner.feed(data)
            self.stats.crc_errors += scanner.stats.sum_errors - before
            for frame in frames:
                self._handle(frame, now)

    def _handle(self, frame: Frame, t_rx: float) -> None:
        if frame.device_id != self.slave_id:
            self.stats.other_slave += 1
            return
        self.stats.requests += 1
        self.accesses[frame.cmd] += 1
        c = self.profile.commands
        if frame.cmd in (c.read_force, c.run_state, c.read_opening):
            # The state as of the moment the request would have been in on a real wire.
            self._wait_until(t_rx + (6 + len(frame.data)) * 10.0 / self.baudrate)
        reply = self._execute(frame.cmd, frame.data)
        if reply is None:
            self.stats.unknown += 1
            return
        self.stats.replies += 1
        new_id = None
        if frame.cmd == self.profile.commands.set_id and reply == b"\x01":
            new_id = struct.unpack("<H", frame.data)[0]
        self._send(encode_reply(self.slave_id, frame.cmd, reply), t_rx, 6 + len(frame.data))
        if new_id is not None:
            self.slave_id = new_id

    # -- the commands --

    def _fault_bits(self, device_code: int) -> int:
        injected = self.injector.device_fault_code if self.injector is not None else 0
        return (injected or device_code) & 0xFF

    def _ack(self, cmd: int, data: bytes, ok: bool, command: GripperCommand | None = None) -> bytes:
        self.command_log.append(FrameCommand(time.monotonic(), cmd, data, ok, command))
        if not ok:
            self.stats.refusals += 1
        return bytes((self.profile.ack_value if ok else 0,))

    def _u16s(self, data: bytes, n: int) -> tuple[int, ...] | None:
        if len(data) != 2 * n:
            return None
        return struct.unpack(f"<{n}H", data)

    def _motion(self, cmd: int, data: bytes, opening: int, speed: int, force: int) -> bytes:
        if self._fault_bits(0):
            return self._ack(cmd, data, False)  # a latched (injected) fault refuses motion
        try:
            sent = self.device.command(opening, speed, force)
        except HardwareError:
            return self._ack(cmd, data, False)
        return self._ack(cmd, data, True, sent)

    def _execute(self, cmd: int, data: bytes) -> bytes | None:
        p = self.profile
        c = p.commands

        def within(v: int, r: tuple[int, int]) -> bool:
            return r[0] <= v <= r[1]

        hi, lo = self.limits
        if cmd in (c.close, c.close_hold):
            v = self._u16s(data, 2)
            if v is None or not within(v[0], p.speed_range) or not within(v[1], p.force_range):
                return self._ack(cmd, data, False)
            self._force_setpoint = v[1]
            return self._motion(cmd, data, lo, v[0], v[1])
        if cmd == c.open:
            v = self._u16s(data, 1)
            if v is None or not within(v[0], p.speed_range):
                return self._ack(cmd, data, False)
            return self._motion(cmd, data, hi, v[0], p.seek_force)
        if cmd == c.seek:
            v = self._u16s(data, 1)
            if v is None or not within(v[0], p.opening_range):
                return self._ack(cmd, data, False)
            return self._motion(cmd, data, max(lo, min(hi, v[0])), p.seek_speed, p.seek_force)
        if cmd == c.stop:
            if data:
                return self._ack(cmd, data, False)
            try:
                self.device.stop()
            except HardwareError:
                return self._ack(cmd, data, False)
            return self._ack(cmd, data, True)
        if cmd == c.set_limits:
            v = self._u16s(data, 2)
            if v is None or not 0 <= v[1] <= v[0] <= p.units_max:
                return self._ack(cmd, data, False)
            self.limits = (v[0], v[1])
            return self._ack(cmd, data, True)
        if cmd == c.save:
            return self._ack(cmd, data, not data)
        if cmd == c.set_id:
            v = self._u16s(data, 1)
            return self._ack(cmd, data, v is not None and 1 <= v[0] <= 254)
        if cmd == c.read_limits:
            return struct.pack("<HH", hi, lo)
        if cmd in (c.run_state, c.read_force, c.read_opening):
            try:
                s = self.device.read_state()
            except HardwareError:
                return None  # a device that cannot be read does not answer
            opening = max(0, min(0xFFFF, int(s.opening)))
            if cmd == c.read_opening:
                return struct.pack("<H", opening)
            if cmd == c.read_force:
                force = max(0, min(0xFFFF, int(s.force)))
                return struct.pack("<HHH", opening, force, self._force_setpoint)
            return struct.pack(
                "<BBBHH",
                p.encode_status(s.status),
                self._fault_bits(s.error_code),
                max(0, min(255, int(s.temperature_c))),
                opening,
                self._force_setpoint,
            )
        return None
