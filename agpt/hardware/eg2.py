"""Driver for EG2-class grippers over Modbus RTU (minimalmodbus), behind the Gripper contract.

One call = at most ``1 + retries`` Modbus transactions and never longer than ``call_budget_s``:

* ``command()`` is ONE function-16 write of the set-point block (opening, speed, force), which
  starts the motion; ``read_state()`` is ONE function-3 read of the state block.
* Every attempt gets ``min(attempt_timeout_s, time left in the budget)``; a new attempt starts only
  if the time left covers at least one round trip at the link's baud rate. The read deadline is
  enforced by :class:`DeadlinePort`, the serial-like object minimalmodbus talks through, so the
  budget holds however minimalmodbus sizes its reads.
* Timeouts and CRC/framing errors are retried (all our requests are idempotent: writing the same
  set-points, stop or clear twice has the same effect as once); Modbus exception replies are not
  (the device has answered; asking again gets the same answer), except "busy" (code 6).
* Failures are typed (:mod:`agpt.hardware.errors`): DeviceTimeout, FramingError,
  ModbusExceptionReply (with the code), DeviceFault (a fault code in the state, when
  ``EG2Config.raise_on_fault``), DeviceDisconnected for a port that fails at the OS level
  (``termios.error``, ``OSError``, ``SerialException``, a closed port; never retried),
  HardwareError for a port that cannot be opened.

Addresses, field order, scales, status values and fault meanings come from the profile
(:mod:`agpt.hardware.profiles`); none is written here.
"""

from __future__ import annotations

import termios
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import minimalmodbus
import serial

from agpt.hardware.base import Gripper, GripperCommand, GripperState
from agpt.hardware.errors import (
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    FramingError,
    HardwareError,
    ModbusExceptionReply,
)
from agpt.hardware.gripper_port import DeadlinePort, close_gripper_serial, open_gripper_serial
from agpt.hardware.profiles import EG2_4C2, FaultInfo, ModbusGripperProfile

T = TypeVar("T")

#: Modbus exception code "slave device busy": the one exception reply worth retrying.
_BUSY = 6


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


def _exception_code(reply: bytes) -> int | None:
    """Exception code of a raw RTU exception reply, None if ``reply`` is not one."""
    if len(reply) >= 3 and reply[1] & 0x80:
        return reply[2]
    return None


def _with_context(err: HardwareError, attempts: int, elapsed_s: float) -> HardwareError:
    """The same error type, its message extended with the attempts made and the time spent."""
    message = f"{err} (after {attempts} attempt(s), {elapsed_s * 1e3:.1f} ms)"
    if isinstance(err, ModbusExceptionReply):
        return ModbusExceptionReply(message, err.code)
    return type(err)(message)


class EG2Gripper(Gripper):
    """An EG2-class gripper on a Modbus RTU link (docs/hardware.md#eg2-agpthardwareeg2eg2gripper).

    ``port`` is a device path (opened here, 8N1 at ``baudrate``) or an already open serial-like
    object (used as is, and not closed by ``disconnect()``). Not thread-safe: one owner (the
    control loop) makes all calls, as on a half-duplex bus only one transaction can be in flight.
    """

    def __init__(
        self,
        port: str | Any,
        slave_id: int = 1,
        baudrate: int = 115200,
        profile: ModbusGripperProfile = EG2_4C2,
        config: EG2Config | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1 <= slave_id <= 247:
            raise ValueError(f"slave_id {slave_id} outside 1..247")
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
        self._port: DeadlinePort | None = None
        self._instrument: minimalmodbus.Instrument | None = None
        #: Transactions attempted / failed by kind, and retries used, since connect().
        self.counters: dict[str, int] = {
            "transactions": 0,
            "timeouts": 0,
            "framing_errors": 0,
            "exception_replies": 0,
            "retries": 0,
        }
        self.last_state: GripperState | None = None
        self.last_command: GripperCommand | None = None
        #: The port failure that ended this connection (None while the port works).
        self.error: DeviceDisconnected | None = None
        #: disconnect() got its stop through (False: not asked for, or the port was gone).
        self.stopped_on_disconnect = False

    # -- lifecycle --

    @property
    def connected(self) -> bool:
        return self._instrument is not None

    def connect(self) -> None:
        if self._instrument is not None:
            return
        self._serial, self._owns_serial = open_gripper_serial(
            self.port,
            self.profile,
            self.baudrate,
            self.config.attempt_timeout_s,
            self.config.call_budget_s,
        )
        self._port = DeadlinePort(self._serial)
        instrument = minimalmodbus.Instrument(self._port, self.slave_id, minimalmodbus.MODE_RTU)
        instrument.clear_buffers_before_each_transaction = True
        instrument.close_port_after_each_call = False
        instrument.precalculate_read_size = True
        self._instrument = instrument
        try:
            # The device may still be booting: keep trying for the whole connect budget.
            self.last_state = self._call(
                self._read_state_once, self.config.connect_budget_s, max_attempts=1000
            )
        except HardwareError:
            self._release()
            raise

    def disconnect(self) -> None:
        if self._instrument is None:
            return
        self.stopped_on_disconnect = False
        try:
            if self.config.stop_on_disconnect:
                self.stop()
                self.stopped_on_disconnect = True
        except HardwareError:
            pass  # the port is going away anyway; a dead device cannot be stopped from here
        finally:
            self._release()

    def _release(self) -> None:
        close_gripper_serial(self._serial, self._owns_serial)
        self._serial = None
        self._port = None
        self._instrument = None

    def __enter__(self) -> EG2Gripper:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.disconnect()

    # -- transactions --

    @property
    def port_name(self) -> str:
        """The port as a user named it (the path, or the serial object's own name)."""
        if isinstance(self.port, str):
            return self.port
        name = getattr(self.port, "port", None)
        return name if isinstance(name, str) else f"<{type(self.port).__name__}>"

    def _disconnected(self, exc: BaseException) -> DeviceDisconnected:
        detail = f"{type(exc).__module__}.{type(exc).__name__}: {exc}".removeprefix("builtins.")
        self.error = DeviceDisconnected(
            f"gripper port {self.port_name} failed ({detail})", self.port_name, "gripper"
        )
        return self.error

    def _min_attempt_s(self) -> float:
        """Shortest time in which one round trip can succeed: wire time of a state read (the
        longest exchange) plus the device turnaround."""
        wire_bytes = 8 + 5 + 2 * max(self.profile.state_count, self.profile.setpoint_count)
        return wire_bytes * 10.0 / self.baudrate + self.profile.turnaround_s / 2

    def _call(
        self, op: Callable[[], T], budget_s: float | None = None, max_attempts: int | None = None
    ) -> T:
        """Run one transaction with bounded retries inside the time budget."""
        if self._instrument is None or self._port is None:
            raise HardwareError("EG2Gripper is not connected: call connect() first")
        port = self._port
        if not port.is_open:
            raise DeviceDisconnected(
                f"gripper port {self.port_name} is closed", self.port_name, "gripper"
            )
        cfg = self.config
        t0 = time.monotonic()
        deadline = t0 + (cfg.call_budget_s if budget_s is None else budget_s)
        min_attempt = self._min_attempt_s()
        last: HardwareError | None = None
        attempts = 0
        if max_attempts is None:
            max_attempts = 1 + cfg.retries
        while attempts < max_attempts:
            remaining = deadline - time.monotonic()
            if attempts and remaining < min_attempt:
                break  # not enough budget left for a round trip: do not start one
            if attempts:
                self.counters["retries"] += 1
            attempts += 1
            port.deadline = time.monotonic() + min(cfg.attempt_timeout_s, max(remaining, 0.0))
            self.counters["transactions"] += 1
            try:
                return op()
            except minimalmodbus.NoResponseError as exc:
                self.counters["timeouts"] += 1
                last = DeviceTimeout(f"no reply from slave {self.slave_id}: {exc}")
            except minimalmodbus.SlaveReportedException as exc:
                self.counters["exception_replies"] += 1
                code = _exception_code(port.last_reply)
                code = -1 if code is None else code
                err = ModbusExceptionReply(
                    f"slave {self.slave_id} replied Modbus exception {code}: {exc}", code
                )
                if code != _BUSY:
                    raise err from exc
                last = err
            except (minimalmodbus.InvalidResponseError, minimalmodbus.LocalEchoError) as exc:
                self.counters["framing_errors"] += 1
                last = FramingError(f"bad reply from slave {self.slave_id}: {exc}")
            except serial.SerialTimeoutException as exc:
                self.counters["timeouts"] += 1
                last = DeviceTimeout(f"write to the gripper port timed out: {exc}")
            except minimalmodbus.ModbusException as exc:
                self.counters["framing_errors"] += 1
                last = FramingError(f"Modbus error with slave {self.slave_id}: {exc}")
            except (serial.SerialException, OSError, termios.error) as exc:
                # The port itself failed (adapter pulled, emulator gone): not worth a retry.
                raise self._disconnected(exc) from exc
        assert last is not None
        raise _with_context(last, attempts, time.monotonic() - t0)

    def _instr(self) -> minimalmodbus.Instrument:
        assert self._instrument is not None
        return self._instrument

    def _read_state_once(self) -> GripperState:
        p = self.profile
        raw = self._instr().read_registers(p.state_start, p.state_count, functioncode=3)
        t_s = self._clock()
        values: dict[str, int] = {}
        for name, value in zip(p.state_fields, raw, strict=True):
            if name in p.signed_state_fields and value >= 0x8000:
                value -= 0x10000
            values[name] = value
        force = values["force"]
        return GripperState(
            t_s=t_s,
            opening=values["opening"],
            force=force,
            force_n=p.force_to_n(force),
            current_ma=values.get("current_ma", 0),
            temperature_c=values.get("temperature_c", 0),
            status=p.decode_status(values["status"]),
            error_code=values["error_code"],
        )

    # -- Gripper --

    def read_state(self) -> GripperState:
        state = self._call(self._read_state_once)
        self.last_state = state
        if self.config.raise_on_fault and state.faulted:
            self.raise_fault(state.error_code)
        return state

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        cmd = GripperCommand(int(opening), int(speed), int(force))  # range-checked 0..1000
        p = self.profile
        values_by_name = {"opening": cmd.opening, "speed": cmd.speed, "force": cmd.force}
        values = [values_by_name[name] for name in p.setpoint_fields]
        self._call(lambda: self._instr().write_registers(p.setpoint_start, values))
        self.last_command = cmd
        return cmd

    def _write_single(self, address: int, value: int) -> None:
        fc = self.profile.single_write_function
        self._call(lambda: self._instr().write_register(address, value, functioncode=fc))

    def stop(self) -> None:
        self._write_single(self.profile.stop_register, self.profile.stop_value)

    def clear_error(self) -> None:
        self._write_single(self.profile.clear_error_register, self.profile.clear_error_value)

    # -- faults --

    def fault_info(self, code: int) -> FaultInfo:
        """Meaning of a device fault code, from the profile's table."""
        return self.profile.fault_info(code)

    def raise_fault(self, code: int) -> None:
        """Raise DeviceFault for ``code`` with its decoded meaning."""
        info = self.fault_info(code)
        hint = "" if info.clearable else " (not clearable by clear_error)"
        raise DeviceFault(f"gripper fault {code} {info.name}: {info.description}{hint}", code)

    def check_fault(self) -> GripperState:
        """Read the state and raise DeviceFault if the device reports a fault."""
        state = self._call(self._read_state_once)
        self.last_state = state
        if state.faulted:
            self.raise_fault(state.error_code)
        return state
