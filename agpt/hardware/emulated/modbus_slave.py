"""An emulated EG2 gripper: a Modbus RTU slave on a pseudo-terminal, driven by any Gripper.

Speaks real Modbus RTU (function 3 read holding registers, 6 write single register, 16 write
multiple registers; CRC-16/MODBUS; exception replies 01 illegal function, 02 illegal data address,
03 illegal data value, 04 slave device failure). The register map comes from a
:class:`~agpt.hardware.profiles.ModbusGripperProfile`:

* the set-point block (read/write, 0..units_max): a write stores the values and starts a motion
  with the stored opening/speed/force, as the profile says the device does;
* the stop and clear-error registers (write ``stop_value`` / ``clear_error_value``; 0 is a no-op;
  they read back as 0);
* the state block (read-only), filled from ``device.read_state()`` at each read.

Anything else is "illegal data address". Requests for another slave id are ignored, a request with
a bad CRC is dropped silently (what a Modbus slave must do), broadcasts (id 0) are executed without
a reply. Replies leave after ``turnaround_s`` plus the wire time of request and reply at the
configured baud rate, so that the driver's time budget meets realistic latencies; a read takes
the device's state at the moment the request would have been in on a real wire (its wire time
after it reached the pty).
"""

from __future__ import annotations

import struct
import time
from collections import Counter, deque
from dataclasses import dataclass

from agpt.hardware.base import Gripper
from agpt.hardware.emulated.faults import FaultInjector
from agpt.hardware.emulated.gripper_slave import FRAME_TIMEOUT_S, GripperSlave
from agpt.hardware.errors import HardwareError
from agpt.hardware.profiles import EG2_4C2, ModbusGripperProfile


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def modbus_crc16(data: bytes | bytearray) -> int:
    """CRC-16/MODBUS (reflected 0x8005, init 0xFFFF); sent low byte first."""
    crc = 0xFFFF
    for byte in data:
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ byte) & 0xFF]
    return crc


def rtu_frame(pdu_with_address: bytes) -> bytes:
    """Append the CRC to ``address + pdu``."""
    return pdu_with_address + struct.pack("<H", modbus_crc16(pdu_with_address))


# Modbus exception codes.
ILLEGAL_FUNCTION = 0x01
ILLEGAL_DATA_ADDRESS = 0x02
ILLEGAL_DATA_VALUE = 0x03
SLAVE_DEVICE_FAILURE = 0x04


class _ModbusError(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


@dataclass(slots=True)
class SlaveStats:
    requests: int = 0  # well-formed requests addressed to us (or broadcast)
    replies: int = 0  # normal replies sent (before fault injection)
    exceptions: int = 0  # exception replies sent
    crc_errors: int = 0  # requests dropped for a bad CRC
    incomplete: int = 0  # partial requests dropped at the frame timeout
    other_slave: int = 0  # requests for another slave id (ignored)


@dataclass(frozen=True, slots=True)
class RegisterWrite:
    """One accepted register write, as the slave executed it (for tests and run reports)."""

    t_s: float  # time.monotonic() when the slave executed the write
    function: int  # 6 or 16
    address: int  # first register
    values: tuple[int, ...]


class EG2ModbusSlave(GripperSlave):
    """The EG2 register map served on a pty; ``path`` is what the driver opens."""

    profile: ModbusGripperProfile
    thread_name = "eg2-slave"

    def __init__(
        self,
        device: Gripper,
        profile: ModbusGripperProfile = EG2_4C2,
        slave_id: int = 1,
        *,
        injector: FaultInjector | None = None,
        turnaround_s: float = 0.001,
        baudrate: int | None = None,
    ) -> None:
        super().__init__(device, profile, slave_id, injector, turnaround_s, baudrate)
        self.stats = SlaveStats()
        #: (function code, register address) of every register access served, for coverage tests.
        self.accesses: Counter[tuple[int, int]] = Counter()
        #: Every accepted write (after validation), time-stamped, newest last (bounded).
        self.write_log: deque[RegisterWrite] = deque(maxlen=100_000)
        self._setpoints = [0] * profile.setpoint_count

    # -- lifecycle --

    # -- framing --

    @staticmethod
    def _expected_len(buf: bytes | bytearray) -> int | None:
        """Request length from its first bytes; None while unknown, -1 for unknown functions."""
        if len(buf) < 2:
            return None
        fc = buf[1]
        if fc in (3, 6):
            return 8
        if fc == 16:
            return None if len(buf) < 7 else 9 + buf[6]
        return -1

    def _run(self) -> None:
        buf = bytearray()
        last_rx = time.monotonic()
        while not self._stop.is_set():
            if self._port_request is not None:
                self._apply_port_request()
            pty = self._pty
            data = pty.read(0.01)
            if pty.closed:
                buf.clear()
                self._stop.wait(0.01)  # vanished: wait for reappear()
                continue
            now = time.monotonic()
            if data:
                buf += data
                last_rx = now
            elif buf and now - last_rx > FRAME_TIMEOUT_S:
                # Silence ended an incomplete or unknown frame: process it whole (an unknown
                # function still deserves an exception reply if its CRC is right).
                self._handle_frame(bytes(buf), complete=False)
                buf.clear()
                continue
            while buf:
                need = self._expected_len(buf)
                if need is None or need < 0 or len(buf) < need:
                    break
                frame = bytes(buf[:need])
                del buf[:need]
                if not self._handle_frame(frame, complete=True):
                    # Bad CRC: drop everything up to the next silence, as a slave resyncs.
                    buf.clear()

    def _handle_frame(self, frame: bytes, complete: bool) -> bool:
        """Serve one frame; False when it was dropped for a bad CRC or length."""
        if len(frame) < 4 or modbus_crc16(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
            if complete:
                self.stats.crc_errors += 1
            else:
                self.stats.incomplete += 1
            return False
        address, fc = frame[0], frame[1]
        if address not in (self.slave_id, 0):
            self.stats.other_slave += 1
            return True
        self.stats.requests += 1
        t_rx = time.monotonic()
        if fc == 3:
            # A device reads its registers once the request is in, which on a real wire is the
            # request's wire time after the host sent it (the pty delivers it at once).
            self._wait_until(t_rx + len(frame) * 10.0 / self.baudrate)
        try:
            reply_pdu = self._execute(fc, frame[2:-2])
        except _ModbusError as exc:
            reply_pdu = bytes((fc | 0x80, exc.code))
            self.stats.exceptions += 1
        else:
            self.stats.replies += 1
        if address == 0:
            return True  # broadcast: executed, never answered
        reply = rtu_frame(bytes((self.slave_id,)) + reply_pdu)
        self._send(reply, t_rx, len(frame))
        return True

    # -- register semantics --

    def _execute(self, fc: int, body: bytes) -> bytes:
        if fc == 3:
            if len(body) != 4:
                raise _ModbusError(ILLEGAL_DATA_VALUE)
            start, count = struct.unpack(">HH", body)
            if not 1 <= count <= 125:
                raise _ModbusError(ILLEGAL_DATA_VALUE)
            values = self._read(start, count)
            return bytes((3, 2 * count)) + struct.pack(f">{count}H", *values)
        if fc == 6:
            if len(body) != 4:
                raise _ModbusError(ILLEGAL_DATA_VALUE)
            start, value = struct.unpack(">HH", body)
            self._write(start, [value], 6)
            return bytes((6,)) + body
        if fc == 16:
            if len(body) < 5:
                raise _ModbusError(ILLEGAL_DATA_VALUE)
            start, count, nbytes = struct.unpack(">HHB", body[:5])
            if not 1 <= count <= 123 or nbytes != 2 * count or len(body) != 5 + nbytes:
                raise _ModbusError(ILLEGAL_DATA_VALUE)
            values = list(struct.unpack(f">{count}H", body[5:]))
            self._write(start, values, 16)
            return bytes((16,)) + struct.pack(">HH", start, count)
        raise _ModbusError(ILLEGAL_FUNCTION)

    def _fault_code(self, device_code: int) -> int:
        injected = self.injector.device_fault_code if self.injector is not None else 0
        return injected or device_code

    def _read(self, start: int, count: int) -> list[int]:
        p = self.profile
        addresses = range(start, start + count)
        state_regs: dict[int, int] = {}
        if any(p.state_start <= a < p.state_start + p.state_count for a in addresses):
            try:
                state = self.device.read_state()
            except HardwareError as exc:
                raise _ModbusError(SLAVE_DEVICE_FAILURE) from exc
            fields = {
                "force": state.force,
                "opening": state.opening,
                "current_ma": state.current_ma,
                "temperature_c": state.temperature_c,
                "error_code": self._fault_code(state.error_code),
                "status": p.encode_status(state.status),
            }
            for i, name in enumerate(p.state_fields):
                state_regs[p.state_start + i] = int(fields[name]) & 0xFFFF
        out = []
        for a in addresses:
            if a in state_regs:
                out.append(state_regs[a])
            elif p.setpoint_start <= a < p.setpoint_start + p.setpoint_count:
                out.append(self._setpoints[a - p.setpoint_start])
            elif a in (p.stop_register, p.clear_error_register):
                out.append(0)
            else:
                raise _ModbusError(ILLEGAL_DATA_ADDRESS)
        for a in addresses:
            self.accesses[(3, a)] += 1
        return out

    def _write(self, start: int, values: list[int], fc: int) -> None:
        p = self.profile
        addresses = range(start, start + len(values))
        # Validate the whole request before acting on any of it: a rejected write changes nothing.
        for a, v in zip(addresses, values, strict=True):
            if p.setpoint_start <= a < p.setpoint_start + p.setpoint_count:
                if not 0 <= v <= p.units_max:
                    raise _ModbusError(ILLEGAL_DATA_VALUE)
            elif a == p.stop_register:
                if v not in (0, p.stop_value):
                    raise _ModbusError(ILLEGAL_DATA_VALUE)
            elif a == p.clear_error_register:
                if v not in (0, p.clear_error_value):
                    raise _ModbusError(ILLEGAL_DATA_VALUE)
            else:
                raise _ModbusError(ILLEGAL_DATA_ADDRESS)  # read-only or unmapped
        for a in addresses:
            self.accesses[(fc, a)] += 1
        self.write_log.append(RegisterWrite(time.monotonic(), fc, start, tuple(values)))
        try:
            motion = False
            for a, v in zip(addresses, values, strict=True):
                if p.setpoint_start <= a < p.setpoint_start + p.setpoint_count:
                    self._setpoints[a - p.setpoint_start] = v
                    motion = True
                elif a == p.stop_register and v == p.stop_value:
                    self.device.stop()
                elif a == p.clear_error_register and v == p.clear_error_value:
                    if self.injector is not None:
                        self.injector.clear_device_fault()
                    self.device.clear_error()
            faulted = self._fault_code(0) != 0
            if motion and not faulted:
                sp = dict(zip(p.setpoint_fields, self._setpoints, strict=True))
                self.device.command(sp["opening"], sp["speed"], sp["force"])
        except HardwareError as exc:
            raise _ModbusError(SLAVE_DEVICE_FAILURE) from exc
