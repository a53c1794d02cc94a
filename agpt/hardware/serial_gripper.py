"""What both EG2 drivers share: the driver configuration, the port they own, bounded retries.

:class:`SerialGripper` is the base of :class:`agpt.hardware.eg2.EG2Gripper` (Modbus RTU) and
:class:`agpt.hardware.eg2_4b.EG2FrameGripper` (the framed protocol). A transport supplies one
attempt of a transaction and the wire size of its longest exchange; the base runs the attempts
inside the call budget (:meth:`SerialGripper._with_retries`), names the port, reads the state
with the fault check and decodes fault codes through the profile.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from agpt.hardware.base import Gripper, GripperCommand, GripperState
from agpt.hardware.errors import (
    DeviceDisconnected,
    DeviceFault,
    HardwareError,
    ModbusExceptionReply,
    port_label,
)
from agpt.hardware.gripper_port import close_gripper_serial, open_gripper_serial
from agpt.hardware.profiles import DeviceProfile, FaultInfo

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class EG2Config:
    """Timing and policy of the driver. Defaults suit a 160 Hz loop with one read + one write."""

    #: Reply timeout of one transaction.
    attempt_timeout_s: float = 0.015
    #: Retries after a timeout or a framing/CRC error (so at most 1 + retries transactions).
    retries: int = 1
    #: Hard ceiling on the wall time of one driver call, retries included.
    call_budget_s: float = 0.030
    #: Budget of connect()'s check that the device answers (it may be waking up).
    connect_budget_s: float = 0.5
    #: Raise DeviceFault from read_state() when the error register is non-zero. Off by default:
    #: the controller reads ``state.faulted`` and routes to its fault state with the state intact.
    raise_on_fault: bool = False
    #: Send stop() in disconnect() so the fingers do not keep moving after the host lets go.
    stop_on_disconnect: bool = True

    def __post_init__(self) -> None:
        if self.attempt_timeout_s <= 0 or self.call_budget_s <= 0 or self.retries < 0:
            raise ValueError("EG2Config: timeouts must be positive and retries >= 0")

    @classmethod
    def from_ms(cls, attempt_timeout_ms: float, retries: int, call_budget_ms: float) -> EG2Config:
        """The driver timing a link is configured with (milliseconds); connect() gets five call
        budgets, at least 0.5 s (a device waking up)."""
        return cls(
            attempt_timeout_s=attempt_timeout_ms / 1000.0,
            retries=retries,
            call_budget_s=call_budget_ms / 1000.0,
            connect_budget_s=max(0.5, 5 * call_budget_ms / 1000.0),
        )


class Retry(Exception):
    """Raised by a transport's attempt for a failure worth another attempt (a timeout, a framing
    or CRC error, a busy device), carrying the typed error to raise if none is left."""

    def __init__(self, error: HardwareError) -> None:
        super().__init__(str(error))
        self.error = error


def with_context(err: HardwareError, attempts: int, elapsed_s: float) -> HardwareError:
    """The same error type, its message extended with the attempts made and the time spent."""
    message = f"{err} (after {attempts} attempt(s), {elapsed_s * 1e3:.1f} ms)"
    if isinstance(err, ModbusExceptionReply):
        return ModbusExceptionReply(message, err.code)
    return type(err)(message)


class SerialGripper(Gripper):
    """A gripper on a serial link: the part of a driver that does not depend on the protocol.

    ``port`` is a device path (opened by the driver with the profile's serial settings) or an
    already open serial-like object (used as is, and not closed by ``disconnect()``). Not
    thread-safe: one owner (the control loop) makes all calls.
    """

    #: The slave ids the protocol can address.
    SLAVE_IDS: ClassVar[range] = range(1, 248)
    #: How a fault code reads in an error message (Modbus: the register's value; the framed
    #: protocol: its fault bits, in hex).
    FAULT_CODE_FORMAT: ClassVar[str] = "{}"
    #: The transport's own counters, besides transactions, timeouts and retries.
    EXTRA_COUNTERS: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        port: str | Any,
        slave_id: int,
        baudrate: int,
        profile: DeviceProfile,
        config: EG2Config | None,
        clock: Callable[[], float],
    ) -> None:
        ids = self.SLAVE_IDS
        if slave_id not in ids:
            raise ValueError(f"slave_id {slave_id} outside {ids.start}..{ids.stop - 1}")
        self.port = port
        self.slave_id = slave_id
        self.baudrate = baudrate
        self.profile = profile
        self.config = config or EG2Config()
        self.max_force_n = profile.max_force_n
        self.stroke_mm = profile.stroke_mm
        self._clock = clock
        self._serial: Any = None
        self._owns_serial = False
        #: Transactions attempted / failed by kind, and retries used, since connect().
        self.counters: dict[str, int] = {
            "transactions": 0,
            "timeouts": 0,
            **dict.fromkeys(self.EXTRA_COUNTERS, 0),
            "retries": 0,
        }
        self.last_state: GripperState | None = None
        self.last_command: GripperCommand | None = None

    def __enter__(self) -> SerialGripper:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    def _open_serial(self) -> None:
        """Open the port with the profile's serial settings (or take the caller's)."""
        cfg = self.config
        self._serial, self._owns_serial = open_gripper_serial(
            self.port, self.profile, self.baudrate, cfg.attempt_timeout_s, cfg.call_budget_s
        )

    def _close_serial(self) -> None:
        """Close the port if the driver opened it; the caller's own port stays open."""
        close_gripper_serial(self._serial, self._owns_serial)
        self._serial = None

    @property
    def port_name(self) -> str:
        """The port as a user named it (the path, or the serial object's own name)."""
        return port_label(self.port)

    def _disconnected(self, exc: BaseException | None) -> DeviceDisconnected:
        """The error for a port that failed at the OS level (``exc``) or was closed (None)."""
        if exc is None:
            detail = "closed"
        else:
            detail = f"{type(exc).__module__}.{type(exc).__name__}: {exc}".removeprefix("builtins.")
        return DeviceDisconnected(
            f"gripper port {self.port_name} failed ({detail})", self.port_name, "gripper"
        )

    # -- what a transport supplies --

    def _wire_bytes(self) -> int:
        """Bytes on the wire of the longest exchange (request and reply)."""
        raise NotImplementedError

    def _read(self, full: bool) -> GripperState:
        """One state read in one call budget (``full``: everything the protocol can tell)."""
        raise NotImplementedError

    # -- shared --

    def _min_attempt_s(self) -> float:
        """Shortest time in which one round trip can succeed: the wire time of the longest
        exchange plus the device turnaround."""
        return self._wire_bytes() * 10.0 / self.baudrate + self.profile.turnaround_s / 2

    def _with_retries(
        self, attempt: Callable[[float], T], deadline: float, max_attempts: int | None = None
    ) -> T:
        """Run ``attempt(attempt_deadline)`` until it succeeds, at most ``1 + retries`` times
        (or ``max_attempts``), never starting one the time left before ``deadline`` cannot
        hold. An attempt raises :class:`Retry` for a failure worth another; the last such
        failure is raised with the attempts made and the time spent."""
        cfg = self.config
        t0 = time.monotonic()
        min_attempt = self._min_attempt_s()
        limit = 1 + cfg.retries if max_attempts is None else max_attempts
        attempts = 0
        last: HardwareError | None = None
        while attempts < limit:
            remaining = deadline - time.monotonic()
            if attempts and remaining < min_attempt:
                break  # not enough budget left for a round trip: do not start one
            if attempts:
                self.counters["retries"] += 1
            attempts += 1
            self.counters["transactions"] += 1
            try:
                return attempt(time.monotonic() + min(cfg.attempt_timeout_s, max(remaining, 0.0)))
            except Retry as retry:
                last = retry.error
        assert last is not None
        raise with_context(last, attempts, time.monotonic() - t0)

    def read_state(self) -> GripperState:
        state = self._read(full=False)
        self.last_state = state
        if self.config.raise_on_fault and state.faulted:
            self.raise_fault(state.error_code)
        return state

    def check_fault(self) -> GripperState:
        """Read the state and raise DeviceFault if the device reports a fault."""
        state = self._read(full=True)
        self.last_state = state
        if state.faulted:
            self.raise_fault(state.error_code)
        return state

    def fault_info(self, code: int) -> FaultInfo:
        """Meaning of a device fault code, from the profile's table."""
        return self.profile.fault_info(code)

    def raise_fault(self, code: int) -> None:
        """Raise DeviceFault for ``code`` with its decoded meaning."""
        info = self.fault_info(code)
        hint = "" if info.clearable else " (not clearable by clear_error)"
        shown = self.FAULT_CODE_FORMAT.format(code)
        raise DeviceFault(f"gripper fault {shown} {info.name}: {info.description}{hint}", code)
