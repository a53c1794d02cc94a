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
from typing import Any, TypeVar

import minimalmodbus
import serial

from agpt.hardware.base import GripperCommand, GripperState
from agpt.hardware.errors import (
    DeviceDisconnected,
    DeviceTimeout,
    FramingError,
    HardwareError,
    ModbusExceptionReply,
)
from agpt.hardware.gripper_port import DeadlinePort
from agpt.hardware.profiles import EG2_4C2, ModbusGripperProfile
from agpt.hardware.serial_gripper import EG2Config, Retry, SerialGripper

__all__ = ["EG2Config", "EG2Gripper"]

T = TypeVar("T")

#: Modbus exception code "slave device busy": the one exception reply worth retrying.
_BUSY = 6


def _exception_code(reply: bytes) -> int | None:
    """Exception code of a raw RTU exception reply, None if ``reply`` is not one."""
    if len(reply) >= 3 and reply[1] & 0x80:
        return reply[2]
    return None


class EG2Gripper(SerialGripper):
    """An EG2-class gripper on a Modbus RTU link (docs/hardware.md#eg2-agpthardwareeg2eg2gripper).

    ``port`` is a device path (opened here, 8N1 at ``baudrate``) or an already open serial-like
    object (used as is, and not closed by ``disconnect()``). Not thread-safe: one owner (the
    control loop) makes all calls, as on a half-duplex bus only one transaction can be in flight.
    """

    EXTRA_COUNTERS = ("framing_errors", "exception_replies")
    profile: ModbusGripperProfile

    def __init__(
        self,
        port: str | Any,
        slave_id: int = 1,
        baudrate: int = 115200,
        profile: ModbusGripperProfile = EG2_4C2,
        config: EG2Config | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(port, slave_id, baudrate, profile, config, clock)
        self._port: DeadlinePort | None = None
        self._instrument: minimalmodbus.Instrument | None = None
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
        self._open_serial()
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
        self._close_serial()
        self._port = None
        self._instrument = None

    # -- transactions --

    def _disconnected(self, exc: BaseException | None) -> DeviceDisconnected:
        self.error = super()._disconnected(exc)
        return self.error

    def _wire_bytes(self) -> int:
        # A state read (the longest exchange): request 8 bytes, reply 5 plus the registers.
        return 8 + 5 + 2 * max(self.profile.state_count, self.profile.setpoint_count)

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
        deadline = time.monotonic() + (self.config.call_budget_s if budget_s is None else budget_s)

        def attempt(attempt_deadline: float) -> T:
            port.deadline = attempt_deadline
            try:
                return op()
            except minimalmodbus.NoResponseError as exc:
                self.counters["timeouts"] += 1
                raise Retry(DeviceTimeout(f"no reply from slave {self.slave_id}: {exc}")) from exc
            except minimalmodbus.SlaveReportedException as exc:
                self.counters["exception_replies"] += 1
                code = _exception_code(port.last_reply)
                code = -1 if code is None else code
                err = ModbusExceptionReply(
                    f"slave {self.slave_id} replied Modbus exception {code}: {exc}", code
                )
                if code != _BUSY:
                    raise err from exc
                raise Retry(err) from exc
            except (minimalmodbus.InvalidResponseError, minimalmodbus.LocalEchoError) as exc:
                self.counters["framing_errors"] += 1
                raise Retry(FramingError(f"bad reply from slave {self.slave_id}: {exc}")) from exc
            except serial.SerialTimeoutException as exc:
                self.counters["timeouts"] += 1
                timeout = DeviceTimeout(f"write to the gripper port timed out: {exc}")
                raise Retry(timeout) from exc
            except minimalmodbus.ModbusException as exc:
                self.counters["framing_errors"] += 1
                framing = FramingError(f"Modbus error with slave {self.slave_id}: {exc}")
                raise Retry(framing) from exc
            except (serial.SerialException, OSError, termios.error) as exc:
                # The port itself failed (adapter pulled, emulator gone): not worth a retry.
                raise self._disconnected(exc) from exc

        return self._with_retries(attempt, deadline, max_attempts)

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

    def _read(self, full: bool) -> GripperState:
        return self._call(self._read_state_once)  # one block holds everything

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
