"""Typed hardware errors: every driver failure is one of these, never a bare OSError."""

from __future__ import annotations


def port_label(port: object) -> str:
    """A port as a user named it, for messages: the path, or a serial object's own name."""
    if isinstance(port, str):
        return port
    name = getattr(port, "port", None)
    return name if isinstance(name, str) else f"<{type(port).__name__}>"


class HardwareError(Exception):
    """Base class of every error a device or its link raises."""


class DeviceTimeout(HardwareError):
    """The device did not answer within the configured time budget."""


class FramingError(HardwareError):
    """A reply or frame was malformed: bad CRC, wrong length, wrong header."""


class ModbusExceptionReply(HardwareError):
    """The Modbus slave answered with an exception code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class DeviceFault(HardwareError):
    """The device reports a fault code of its own."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


class DeviceDisconnected(HardwareError):
    """The port itself failed or went away: the OS refused a read, a write or a line setting
    (``termios.error``, ``OSError``, ``serial.SerialException``), or the port was closed. A USB
    adapter that is pulled, a powered-down hub, an emulator that stopped. Not transient: the
    controller faults at once (no ride-through) and names ``port`` and ``device``."""

    def __init__(self, message: str, port: str = "", device: str = "") -> None:
        super().__init__(message)
        self.port = port
        self.device = device


#: The OS-level exceptions of a serial port that mean "the port is gone" (mapped to
#: :class:`DeviceDisconnected` by the drivers). ``termios.error`` is not an OSError.
def os_port_errors() -> tuple[type[BaseException], ...]:
    import termios

    import serial

    return (termios.error, OSError, serial.SerialException)
