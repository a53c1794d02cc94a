"""The serial port a gripper driver talks through.

:func:`open_gripper_serial` / :func:`close_gripper_serial` open a port with the profile's serial
settings (or take the caller's serial-like object) and close it again, for both EG2 drivers.
minimalmodbus accepts any object with ``open/close/read/write/is_open`` as its port;
:class:`DeadlinePort` is the one :class:`agpt.hardware.eg2.EG2Gripper` gives it: reads that end
at a deadline.
"""

from __future__ import annotations

import contextlib
import termios
import time
from typing import Any

import serial

from agpt.hardware.errors import HardwareError
from agpt.hardware.profiles import DeviceProfile


def open_gripper_serial(
    port: Any, profile: DeviceProfile, baudrate: int, timeout_s: float, write_timeout_s: float
) -> tuple[Any, bool]:
    """The gripper's serial port, and whether the driver owns it.

    A path is opened with the profile's serial settings (owned: the driver closes it); a
    serial-like object is the caller's (opened if it is closed, never closed by the driver).
    """
    if isinstance(port, str):
        try:
            ser = serial.Serial(
                port=port,
                baudrate=baudrate,
                bytesize=profile.bytesize,
                parity=profile.parity,
                stopbits=profile.stopbits,
                timeout=timeout_s,
                write_timeout=write_timeout_s,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise HardwareError(f"cannot open gripper port {port!r}: {exc}") from exc
        return ser, True
    if not port.is_open:
        port.open()
    return port, False


def close_gripper_serial(ser: Any, owned: bool) -> None:
    """Close a port :func:`open_gripper_serial` opened (the caller's own port stays open)."""
    if ser is not None and owned:
        with contextlib.suppress(serial.SerialException, OSError, termios.error):
            ser.close()


class DeadlinePort:
    """Serial-like wrapper that minimalmodbus uses as its port (it accepts any object with
    ``open/close/read/write/is_open``).

    It adds what minimalmodbus lacks for a control loop: reads end at an absolute deadline set by
    the driver per attempt, an exception reply (5 bytes) ends the read at once instead of waiting
    for the timeout, and the raw reply is kept so that the exception code can be recovered
    (minimalmodbus raises exception replies with a message only).
    """

    def __init__(self, ser: Any) -> None:
        self.ser = ser
        self.deadline = float("inf")
        self.last_reply = b""

    # attributes minimalmodbus reads
    @property
    def port(self) -> str | None:
        name = getattr(self.ser, "port", None)
        return name if isinstance(name, str) else f"<{type(self.ser).__name__}@{id(self.ser):x}>"

    @property
    def baudrate(self) -> int:
        return int(getattr(self.ser, "baudrate", 115200))

    @property
    def timeout(self) -> float | None:
        return max(0.0, self.deadline - time.monotonic())

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        pass  # the deadline rules; minimalmodbus never needs to change it

    @property
    def is_open(self) -> bool:
        return bool(self.ser.is_open)

    def open(self) -> None:
        self.ser.open()

    def close(self) -> None:
        self.ser.close()

    def reset_input_buffer(self) -> None:
        # Drop stale bytes (a late reply to an attempt that already timed out).
        reset = getattr(self.ser, "reset_input_buffer", None)
        if reset is not None:
            reset()

    def reset_output_buffer(self) -> None:
        reset = getattr(self.ser, "reset_output_buffer", None)
        if reset is not None:
            reset()

    def flush(self) -> None:
        flush = getattr(self.ser, "flush", None)
        if flush is not None:
            flush()

    def write(self, data: bytes) -> int | None:
        result = self.ser.write(data)
        return int(result) if result is not None else None

    def _read_some(self, n: int) -> bytes:
        remaining = self.deadline - time.monotonic()
        if remaining <= 0:
            return b""
        self.ser.timeout = remaining
        data = self.ser.read(n)
        return bytes(data)

    def read(self, size: int = 1) -> bytes:
        buf = b""
        while len(buf) < size:
            if len(buf) < 2:
                # Read the address and function code first: they say whether this is a 5-byte
                # exception reply, which would otherwise leave the read waiting for the timeout.
                chunk = self._read_some(min(2 - len(buf), size - len(buf)))
            else:
                exc_len = 5 if buf[1] & 0x80 else size
                if len(buf) >= exc_len:
                    break
                chunk = self._read_some(min(size, exc_len) - len(buf))
            if not chunk:
                break
            buf += chunk
        self.last_reply = buf
        return buf
