"""Driver for the EG2-4B1 over its own framed serial protocol, behind the Gripper contract.

The second transport next to :mod:`agpt.hardware.eg2` (Modbus RTU). Same contract, same base
(:class:`~agpt.hardware.serial_gripper.SerialGripper`), same configuration
(:class:`~agpt.hardware.serial_gripper.EG2Config`: attempt timeout, retries, call budget, connect
budget, ``raise_on_fault``, ``stop_on_disconnect``), same typed errors:

* ``command(opening, speed, force)`` is ONE request, chosen by the profile's rules
  (:class:`~agpt.hardware.profiles.FramedGripperProfile`) from the set-points and the last state
  read: at or above ``open_at`` the open command (0x11) at ``speed``; at or below ``close_at``, or
  closing further on an object with a force below ``seek_force``, the closing command (0x18, or
  0x10) at ``speed`` with ``force`` as the threshold, so the fingers stop on the object at the
  force; otherwise the seek command (0x54) to ``opening``, which carries no speed and no force.
  The returned :class:`~agpt.hardware.base.GripperCommand` is what the device was told, in the
  contract's units, with the profile's assumption for what a command cannot carry.
* ``read_state()`` is the force read (0x14: opening, force, threshold; unless the profile turns
  it off) and the run state (0x41: status, fault bits, temperature, opening), in one call budget;
  the profile's ``run_state_every`` reads the run state every N-th call only (two round trips a
  call are ~5 ms at 115200 baud, most of a 160 Hz tick).
* Every attempt ends at ``min(attempt_timeout_s, budget left)``; timeouts and framing errors (bad
  header, sum, id, command, length; truncated) are retried while the budget covers a round trip
  (every request is idempotent); a refused action (its reply byte is not 1) is not.
* Errors: :class:`DeviceTimeout`, :class:`FramingError`, :class:`CommandRefused` (a
  :class:`DeviceFault`), :class:`DeviceFault` for the fault bits (``check_fault()``, or
  ``read_state()`` with ``raise_on_fault``), :class:`DeviceDisconnected` for a port that fails
  at the OS level (never retried), :class:`HardwareError` for a port that cannot be opened.

Frames, sums and the reply reader are :mod:`agpt.hardware.eg2_frame`.
"""

from __future__ import annotations

import termios
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from agpt.hardware.base import GripperCommand, GripperState
from agpt.hardware.eg2_frame import (
    OVERHEAD,
    Frame,
    encode_request,
    read_reply,
    u16le,
)
from agpt.hardware.errors import (
    DeviceFault,
    DeviceTimeout,
    FramingError,
    HardwareError,
)
from agpt.hardware.profiles import EG2_4B1, FramedGripperProfile
from agpt.hardware.serial_gripper import EG2Config, Retry, SerialGripper

#: Data bytes of the replies (0x41 and the action replies: public driver; 0x14: inferred).
RUN_STATE_LEN = 7  # status u8, fault u8, temperature u8, opening u16, force set-point u16
FORCE_READ_LEN = 6  # opening u16, force u16, force threshold u16
OPENING_READ_LEN = 2
LIMITS_LEN = 4  # max u16, min u16
ACTION_LEN = 1


class CommandRefused(DeviceFault):
    """The device answered an action with something other than "accepted"."""


@dataclass(frozen=True, slots=True)
class RunState:
    """The raw run state (0x41) and force read (0x14) behind the last GripperState."""

    status: int
    faults: int
    temperature_c: int
    opening: int
    force_setpoint: int
    force: int | None = None  # None when 0x14 was not read
    force_opening: int | None = None
    force_threshold: int | None = None


class EG2FrameGripper(SerialGripper):
    """An EG2-4B1 on its framed serial protocol (RS-485, 115200 8N1).

    ``port`` is a device path (opened here) or an already open serial-like object (used as is, not
    closed by ``disconnect()``). Not thread-safe: one owner makes all calls.
    """

    SLAVE_IDS = range(0, 255)
    FAULT_CODE_FORMAT = "0x{:02x}"
    EXTRA_COUNTERS = ("framing_errors", "refusals")
    profile: FramedGripperProfile

    def __init__(
        self,
        port: str | Any,
        slave_id: int = 1,
        baudrate: int = 115200,
        profile: FramedGripperProfile = EG2_4B1,
        config: EG2Config | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(port, slave_id, baudrate, profile, config, clock)
        self.last_run_state: RunState | None = None
        #: The last request sent, as bytes (for logs and tests).
        self.last_request = b""
        self._reads = 0  # read_state() calls, for the run state's period

    # -- lifecycle --

    @property
    def connected(self) -> bool:
        return self._serial is not None

    def connect(self) -> None:
        if self._serial is not None:
            return
        self._open_serial()
        try:
            # The device may still be booting: keep trying for the whole connect budget.
            self.last_state = self._read_state(
                self.config.connect_budget_s, max_attempts=1000, full=True
            )
        except HardwareError:
            self._close_serial()
            raise

    def disconnect(self) -> None:
        if self._serial is None:
            return
        try:
            if self.config.stop_on_disconnect:
                self.stop()
        except HardwareError:
            pass  # the port is going away anyway
        finally:
            self._close_serial()

    # -- transactions --

    def _wire_bytes(self) -> int:
        # A run-state read (the longest exchange): a 6-byte request, a 13-byte reply.
        return (OVERHEAD + 1 + 4) + (OVERHEAD + 1 + RUN_STATE_LEN)

    def _deadline(self, budget_s: float | None) -> float:
        return time.monotonic() + (self.config.call_budget_s if budget_s is None else budget_s)

    def _transact(
        self,
        cmd: int,
        data: bytes,
        data_len: int,
        deadline: float,
        max_attempts: int | None = None,
    ) -> Frame:
        """One request and its reply, retried on timeouts and framing errors before ``deadline``."""
        ser = self._serial
        if ser is None:
            raise HardwareError("EG2FrameGripper is not connected: call connect() first")
        if not ser.is_open:
            raise self._disconnected(None)
        request = encode_request(self.slave_id, cmd, data)

        def attempt(attempt_deadline: float) -> Frame:
            try:
                # Drop stale bytes (a late reply to an attempt that already timed out).
                ser.reset_input_buffer()
                ser.write(request)
                self.last_request = request
                return read_reply(ser, attempt_deadline, self.slave_id, cmd, data_len)
            except DeviceTimeout as exc:
                self.counters["timeouts"] += 1
                raise Retry(exc) from exc
            except FramingError as exc:
                self.counters["framing_errors"] += 1
                raise Retry(exc) from exc
            except serial.SerialTimeoutException as exc:
                self.counters["timeouts"] += 1
                err = DeviceTimeout(f"write to the gripper port timed out: {exc}")
                raise Retry(err) from exc
            except (serial.SerialException, OSError, termios.error) as exc:
                # The port itself failed (adapter pulled, emulator gone): not worth a retry.
                raise self._disconnected(exc) from exc

        return self._with_retries(attempt, deadline, max_attempts)

    def _action(self, cmd: int, data: bytes = b"") -> None:
        frame = self._transact(cmd, data, ACTION_LEN, self._deadline(None))
        if frame.data[0] != self.profile.ack_value:
            self.counters["refusals"] += 1
            names = self.profile.commands.names()
            raise CommandRefused(
                f"gripper id {self.slave_id} refused {names.get(cmd, 'command')} (0x{cmd:02x}, "
                f"data {data.hex(' ') or '-'}): reply byte {frame.data[0]}",
                frame.data[0],
            )

    def _read_state(
        self,
        budget_s: float | None = None,
        max_attempts: int | None = None,
        full: bool = False,
    ) -> GripperState:
        """The force read (0x14) first, then the run state (0x41), in one budget: the opening and
        force come from the force read (one sample, at the start of the call, as the Modbus
        driver's single block read), status, faults and temperature from the run state. With
        ``run_state_every`` N > 1 the run state is read every N-th call (and always when
        ``full``); the calls between reuse its last status, faults and temperature."""
        p = self.profile
        c = p.commands
        deadline = self._deadline(budget_s)
        force = 0
        force_opening = threshold = None
        if p.read_force_each_state:
            fr = self._transact(c.read_force, b"", FORCE_READ_LEN, deadline, max_attempts)
            force_opening, force, threshold = fr.u16(0), fr.u16(2), fr.u16(4)
        last = self.last_run_state
        due = full or last is None or force_opening is None or self._reads % p.run_state_every == 0
        if due:
            rs = self._transact(c.run_state, b"", RUN_STATE_LEN, deadline, max_attempts)
            run = (rs.u8(0), rs.u8(1), rs.u8(2), rs.u16(3), rs.u16(5))
        else:
            assert last is not None
            run = (last.status, last.faults, last.temperature_c, last.opening, last.force_setpoint)
        self._reads += 1
        t_s = self._clock()
        raw = RunState(
            *run,
            force=force if force_opening is not None else None,
            force_opening=force_opening,
            force_threshold=threshold,
        )
        self.last_run_state = raw
        return GripperState(
            t_s=t_s,
            opening=raw.opening if force_opening is None else force_opening,
            force=force,
            force_n=p.force_to_n(force),
            current_ma=0,  # the protocol has no current reading
            temperature_c=raw.temperature_c,
            status=p.decode_status(raw.status),
            error_code=raw.faults,
        )

    # -- Gripper --

    def _read(self, full: bool) -> GripperState:
        return self._read_state(full=full)

    def plan(
        self, opening: int, speed: int, force: int, state: GripperState | None = None
    ) -> tuple[int, bytes, GripperCommand]:
        """The request ``command()`` sends for these set-points, given the last state read:
        (command code, data, what the device is told in the contract's units). Pure: nothing is
        sent. The rules are the profile's (:class:`FramedGripperProfile`)."""
        cmd = GripperCommand(int(opening), int(speed), int(force))  # range-checked 0..1000
        p = self.profile
        c = p.commands
        if cmd.opening >= p.open_at:
            s = p.clamp(cmd.speed, p.speed_range)
            return c.open, u16le(s), GripperCommand(p.units_max, s, p.seek_force)
        on_object_closing = (
            state is not None
            and state.force >= p.contact_force
            and cmd.opening < state.opening
            and cmd.force < p.seek_force
        )
        if cmd.opening <= p.close_at or on_object_closing:
            s, f = p.clamp(cmd.speed, p.speed_range), p.clamp(cmd.force, p.force_range)
            return p.close_command, u16le(s, f), GripperCommand(0, s, f)
        o = p.clamp(cmd.opening, p.opening_range)
        return c.seek, u16le(o), GripperCommand(o, p.seek_speed, p.seek_force)

    def command(self, opening: int, speed: int, force: int) -> GripperCommand:
        code, data, sent = self.plan(opening, speed, force, self.last_state)
        self._action(code, data)
        self.last_command = sent
        return sent

    def stop(self) -> None:
        self._action(self.profile.commands.stop)

    def clear_error(self) -> None:
        """Clear a latched fault. The public driver knows no clear-fault command: unless the
        profile names one, this reads the state and raises DeviceFault if a fault is latched
        (power-cycle the gripper), and returns quietly if none is."""
        p = self.profile
        if p.clear_error_command is not None:
            self._action(p.clear_error_command)
            return
        state = self._read_state(full=True)
        self.last_state = state
        if state.faulted:
            info = self.fault_info(state.error_code)
            raise DeviceFault(
                f"gripper fault 0x{state.error_code:02x} {info.name}: the {p.name} protocol has "
                "no clear-fault command; power-cycle the gripper",
                state.error_code,
            )

    # -- what the protocol offers beyond the contract --

    def read_opening(self) -> int:
        """The opening alone (0xD9)."""
        c = self.profile.commands
        return self._transact(c.read_opening, b"", OPENING_READ_LEN, self._deadline(None)).u16(0)

    def read_limits(self) -> tuple[int, int]:
        """The opening limits (max, min) (0x13)."""
        c = self.profile.commands
        f = self._transact(c.read_limits, b"", LIMITS_LEN, self._deadline(None))
        return f.u16(0), f.u16(2)

    def set_limits(self, max_opening: int, min_opening: int) -> None:
        """Set the opening limits (0x12; not saved to flash unless ``save()`` follows)."""
        if not 0 <= min_opening <= max_opening <= self.profile.units_max:
            raise ValueError("need 0 <= min_opening <= max_opening <= units_max")
        self._action(self.profile.commands.set_limits, u16le(max_opening, min_opening))
