"""Profiles of EG2-class grippers, as data: one design for both protocols.

:class:`DeviceProfile` holds what every EG2-class gripper has whatever it speaks: the device units
and physical scale (it is an :class:`agpt.profiles.GripperProfile`), the status and fault tables,
the serial settings and the reply timing. Two kinds add their protocol's map:

* :class:`ModbusGripperProfile` -- Modbus RTU holding registers (driver :mod:`agpt.hardware.eg2`,
  emulated slave :mod:`agpt.hardware.emulated.modbus_slave`);
* :class:`FramedGripperProfile` -- the EG2-4B1's own framed serial protocol (``EB 90`` requests,
  ``EE 16`` replies; driver :mod:`agpt.hardware.eg2_4b`, emulated device
  :mod:`agpt.hardware.emulated.eg2_4b_slave`): command codes, the ranges each command accepts and
  what the device is assumed to do with the set-points a command cannot carry.

The drivers, the emulated devices and the tests all read addresses, command codes, field order,
status values and fault codes from a profile; none appears in their logic. A different firmware or
a different member of the family is a new profile, not a code change.

The default :data:`EG2_4C2` follows the documented EG2-4C2 map of the same family. It is **not
yet verified on an EG2-4B**: see ``docs/hardware.md`` for the checklist (addresses, whether
the 3-register write starts the motion, the stop/clear values, the fault code table, the maximum
force, the reply turnaround). :data:`EG2_4B1` follows the public EG2-4B1 driver; what it takes
from that driver and what is inferred is marked field by field below and in ``docs/hardware.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import KW_ONLY, dataclass, field, fields
from types import MappingProxyType

from agpt.hardware.base import UNITS_MAX, GripperStatus
from agpt.profiles import GripperProfile

#: Names of the fields of the state block, as :class:`agpt.hardware.base.GripperState` names them.
STATE_FIELDS = ("force", "opening", "current_ma", "temperature_c", "error_code", "status")
#: Names of the set-point registers, as :class:`agpt.hardware.base.GripperCommand` names them.
SETPOINT_FIELDS = ("opening", "speed", "force")

#: Protocol names, as :attr:`DeviceProfile.protocol` spells them.
MODBUS_RTU = "modbus-rtu"
EG2_FRAMED = "eg2-framed"


@dataclass(frozen=True, slots=True)
class FaultInfo:
    """Meaning of one device fault code."""

    name: str
    description: str
    #: True when ``clear_error()`` is expected to clear it; False when it needs a power cycle or
    #: an operator (the driver still tries, but the controller should not count on it).
    clearable: bool = True


#: EG2 family status register values (docs/hardware.md). The EG2-4B1's run-state byte uses the
#: same six values (public driver: open at the maximum, closed at the minimum, stopped, closing,
#: opening, stopped on the object by the force threshold).
EG2_STATUS_CODES: Mapping[int, GripperStatus] = MappingProxyType(
    {
        1: GripperStatus.OPEN,
        2: GripperStatus.CLOSED,
        3: GripperStatus.STOPPED,
        4: GripperStatus.CLOSING,
        5: GripperStatus.OPENING,
        6: GripperStatus.STOPPED_ON_OBJECT,
    }
)

#: Fault codes of the error register. The EG2-4C2 documentation reports a non-zero error code on a
#: fault without a public table for the EG2-4B; these meanings are the family's usual classes and
#: MUST be checked against the EG2-4B manual (docs/hardware.md). Unknown codes decode as
#: "unknown fault <n>" and are treated as faults all the same.
EG2_FAULT_CODES: Mapping[int, FaultInfo] = MappingProxyType(
    {
        1: FaultInfo("stall", "motor locked or blocked outside a grasp"),
        2: FaultInfo("over_temperature", "driver or motor over temperature", clearable=True),
        3: FaultInfo("over_current", "motor over current"),
        4: FaultInfo("driver_fault", "motor driver fault", clearable=False),
        5: FaultInfo("communication", "internal communication error"),
        6: FaultInfo("under_voltage", "supply voltage too low"),
        7: FaultInfo("over_voltage", "supply voltage too high"),
        8: FaultInfo("encoder", "position sensor fault", clearable=False),
    }
)

#: Fault byte of the EG2-4B1's run state (command 0x41), one bit per fault. The five values and
#: their names are the public driver's; that they are bits that may combine (rather than exclusive
#: codes: the driver's enum would reject a combination) and whether any can be cleared without a
#: power cycle are inferred -- check on a unit.
EG2_4B1_FAULT_BITS: Mapping[int, FaultInfo] = MappingProxyType(
    {
        0x01: FaultInfo("stall", "motor stalled (locked rotor)", clearable=False),
        0x02: FaultInfo("over_temperature", "over temperature", clearable=False),
        0x04: FaultInfo("over_current", "over current", clearable=False),
        0x08: FaultInfo("driver_fault", "motor driver fault", clearable=False),
        0x10: FaultInfo("communication", "internal communication fault", clearable=False),
    }
)


@dataclass(frozen=True, slots=True)
class DeviceProfile(GripperProfile):
    """What every EG2-class device profile holds, whatever protocol it speaks: the gripper's
    mechanics (:class:`agpt.profiles.GripperProfile`: units, stroke, force) and the protocol's
    common part.

    Everything after ``name`` is keyword-only (so that the protocol kinds can add required fields).
    """

    _: KW_ONLY
    #: :data:`MODBUS_RTU` or :data:`EG2_FRAMED`; fixed by the subclass.
    protocol: str = MODBUS_RTU
    #: Grip force in newtons that force = ``units_max`` stands for. The simulator behind the
    #: emulated ports serves its own through a profile copy (``dataclasses.replace(EG2_4C2,
    #: max_force_n=...)``).
    max_force_n: float = 40.0
    #: Serial settings the device ships with.
    baudrate: int = 115200
    parity: str = "N"
    bytesize: int = 8
    stopbits: int = 1
    default_slave_id: int = 1
    #: Worst-case time from the end of a request to the start of the reply (the device's
    #: processing time). Used to size the minimum attempt; measure it on the real device.
    turnaround_s: float = 0.005
    status_codes: Mapping[int, GripperStatus] = field(default_factory=lambda: EG2_STATUS_CODES)
    fault_codes: Mapping[int, FaultInfo] = field(default_factory=lambda: EG2_FAULT_CODES)
    #: True when the error code is a bit mask (each bit one fault of ``fault_codes``), False when
    #: it is one code of the table.
    fault_bitmask: bool = False

    def __post_init__(self) -> None:
        GripperProfile.__post_init__(self)
        if self.units_max <= 0 or self.turnaround_s < 0 or self.baudrate <= 0:
            raise ValueError(f"{self.name}: units_max and baudrate > 0, turnaround_s >= 0")

    def fault_info(self, code: int) -> FaultInfo:
        """Meaning of a fault code (``code`` 0 is "no fault"); bit masks decode bit by bit."""
        if code == 0:
            return FaultInfo("none", "no fault")
        known = self.fault_codes.get(code)
        if known is not None:
            return known
        if self.fault_bitmask and code > 0:
            parts = []
            for bit in range(code.bit_length()):
                value = 1 << bit
                if code & value:
                    parts.append(
                        self.fault_codes.get(
                            value,
                            FaultInfo(f"unknown_0x{value:02x}", f"unknown fault 0x{value:02x}"),
                        )
                    )
            return FaultInfo(
                "+".join(p.name for p in parts),
                "; ".join(p.description for p in parts),
                clearable=all(p.clearable for p in parts),
            )
        return FaultInfo(f"unknown_{code}", f"unknown fault {code}")

    def decode_status(self, raw: int) -> GripperStatus:
        """Status enum for a raw status value (UNKNOWN for values outside the table)."""
        return self.status_codes.get(raw, GripperStatus.UNKNOWN)

    def encode_status(self, status: GripperStatus) -> int:
        """Raw status value for a status (0 for UNKNOWN / unmapped)."""
        for raw, value in self.status_codes.items():
            if value == status:
                return raw
        return 0


@dataclass(frozen=True, slots=True)
class ModbusGripperProfile(DeviceProfile):
    """One gripper's Modbus RTU register map and physical scale.

    Holding registers only (function 3 to read, 16 for the set-point block, 6 or 16 for the single
    control registers). Addresses are the protocol addresses sent on the wire (0-based PDU
    addresses), exactly as the vendor tables print them.
    """

    #: First register of the set-point block; the fields follow in ``setpoint_fields`` order and
    #: are written with ONE multi-register write (function 16), which starts the motion.
    setpoint_start: int
    #: Register that stops the fingers when ``stop_value`` is written to it.
    stop_register: int
    #: Register that clears a latched fault when ``clear_error_value`` is written to it.
    clear_error_register: int
    #: First register of the state block, read in ONE function-3 read; fields in ``state_fields``.
    state_start: int
    setpoint_fields: tuple[str, ...] = SETPOINT_FIELDS
    state_fields: tuple[str, ...] = STATE_FIELDS
    #: State fields that the device sends as two's-complement int16 (the rest are uint16).
    signed_state_fields: frozenset[str] = frozenset({"temperature_c", "current_ma"})
    stop_value: int = 1
    clear_error_value: int = 1
    #: Function code for the single control registers (stop, clear error): 6 or 16.
    single_write_function: int = 6

    def __post_init__(self) -> None:
        DeviceProfile.__post_init__(self)
        if self.protocol != MODBUS_RTU:
            raise ValueError(f"{self.name}: a ModbusGripperProfile speaks {MODBUS_RTU!r}")
        if set(self.setpoint_fields) != set(SETPOINT_FIELDS):
            raise ValueError(
                f"{self.name}: setpoint_fields must be a permutation of {SETPOINT_FIELDS}"
            )
        missing = {"force", "opening", "status", "error_code"} - set(self.state_fields)
        if missing:
            raise ValueError(f"{self.name}: state_fields lacks {sorted(missing)}")
        if self.single_write_function not in (6, 16):
            raise ValueError(f"{self.name}: single_write_function must be 6 or 16")
        blocks = [
            ("set-point block", self.setpoint_start, len(self.setpoint_fields)),
            ("stop register", self.stop_register, 1),
            ("clear-error register", self.clear_error_register, 1),
            ("state block", self.state_start, len(self.state_fields)),
        ]
        for i, (name_a, start_a, n_a) in enumerate(blocks):
            if not (start_a >= 0 and start_a + n_a - 1 <= 0xFFFF):
                raise ValueError(f"{self.name}: {name_a} outside the 16-bit address space")
            for name_b, start_b, n_b in blocks[i + 1 :]:
                if start_a < start_b + n_b and start_b < start_a + n_a:
                    raise ValueError(f"{self.name}: {name_a} overlaps {name_b}")

    # -- derived addresses (so that logic never does address arithmetic of its own) --

    @property
    def setpoint_count(self) -> int:
        return len(self.setpoint_fields)

    @property
    def state_count(self) -> int:
        return len(self.state_fields)

    def setpoint_address(self, field_name: str) -> int:
        """Address of one set-point register."""
        return self.setpoint_start + self.setpoint_fields.index(field_name)

    def state_address(self, field_name: str) -> int:
        """Address of one state register."""
        return self.state_start + self.state_fields.index(field_name)


@dataclass(frozen=True, slots=True)
class FramedCommands:
    """Command codes of the EG2-4B1 framed protocol (all from the public driver)."""

    save: int = 0x01  # store the parameters in flash
    set_id: int = 0x04  # u16 new id
    close: int = 0x10  # close at speed until the force threshold (u16 speed, u16 force)
    close_hold: int = 0x18  # the same, keeping the grip (u16 speed, u16 force)
    open: int = 0x11  # open at speed (u16 speed)
    set_limits: int = 0x12  # opening limits (u16 max, u16 min)
    read_limits: int = 0x13  # -> u16 max, u16 min
    read_force: int = 0x14  # -> opening, force sensor, force threshold (layout inferred)
    stop: int = 0x16  # stop where the fingers are
    run_state: int = 0x41  # -> status u8, fault u8, temperature u8, opening u16, force set u16
    seek: int = 0x54  # go to the opening (u16)
    read_opening: int = 0xD9  # -> u16 opening

    def names(self) -> dict[int, str]:
        return {getattr(self, f.name): f.name for f in fields(self)}


@dataclass(frozen=True, slots=True)
class FramedGripperProfile(DeviceProfile):
    """The EG2-4B1's own framed serial protocol and how ``Gripper.command`` maps onto it.

    Request ``EB 90 | id | len | cmd | data | sum``, reply ``EE 16 | id | len | cmd | data | sum``,
    ``len`` = 1 + data bytes, ``sum`` = (bytes id..data) & 0xFF, data u16 little-endian (the frame
    code is :mod:`agpt.hardware.eg2_frame`).

    ``command(opening, speed, force)`` is one request (the Modbus profile's one write carries a
    target AND a force limit; this protocol carries one or the other):

    1. ``opening >= open_at``: the open command at ``speed``;
    2. ``opening <= close_at``: ``close_command`` at ``speed`` with ``force`` as the threshold (the
       fingers close until they stop on the object at the force);
    3. a closing target (below the measured opening) with ``force < seek_force`` while the fingers
       are on an object (measured force >= ``contact_force``): the force limit is what stops the
       fingers, so ``close_command`` at ``speed`` and ``force`` (the target is not sent);
    4. anything else: the seek command to ``opening``, which carries neither a speed nor a force:
       the device is assumed to move at ``seek_speed`` with ``seek_force`` (inferred; the values
       the driver reports as sent).
    """

    protocol: str = EG2_FRAMED
    commands: FramedCommands = field(default_factory=FramedCommands)
    #: Which closing command ``command(0, speed, force)`` sends: 0x18 keeps the grip (the Gripper
    #: contract's "stop on the object at the force and keep squeezing"), 0x10 stops once there.
    close_command: int = 0x18
    #: Targets at or below this close on the object; at or above ``open_at`` open fully.
    close_at: int = 0
    open_at: int = UNITS_MAX
    #: Ranges the device accepts (the public driver clamps to these before sending).
    speed_range: tuple[int, int] = (1, 1000)
    force_range: tuple[int, int] = (50, 1000)
    opening_range: tuple[int, int] = (1, 1000)
    #: What the device does with the set-points a command cannot carry (inferred, unverified):
    #: the seek command's speed and force, and the open command's force.
    seek_speed: int = 500
    seek_force: int = UNITS_MAX
    #: Measured force (device units, from the force read) from which the fingers are taken to be
    #: on an object (rule 3 above). Inferred: check the force sensor's zero offset on a unit.
    contact_force: int = 10
    #: Data byte of an action reply that means "accepted" (public driver: 1).
    ack_value: int = 1
    #: Command that clears a latched fault: none is known in the public driver (None: clear_error
    #: raises DeviceFault while a fault is latched; power-cycle the gripper).
    clear_error_command: int | None = None
    #: Read 0x14 (force) in every read_state(); False reads only the run state (force = 0).
    read_force_each_state: bool = True
    #: Read the run state (0x41: status, fault bits, temperature) in every N-th read_state()
    #: only; the others are the force read alone and reuse the last status and faults. Timing:
    #: the two reads are two round trips (~2.6 ms each at 115200 baud with a 1 ms turnaround), and
    #: a 160 Hz tick is 6.25 ms with a command write to fit in. 1 reads both every call.
    run_state_every: int = 1

    def __post_init__(self) -> None:
        DeviceProfile.__post_init__(self)
        if self.protocol != EG2_FRAMED:
            raise ValueError(f"{self.name}: a FramedGripperProfile speaks {EG2_FRAMED!r}")
        if self.close_command not in (self.commands.close, self.commands.close_hold):
            raise ValueError(f"{self.name}: close_command must be the close or close_hold code")
        for label, (lo, hi) in (
            ("speed_range", self.speed_range),
            ("force_range", self.force_range),
            ("opening_range", self.opening_range),
        ):
            if not 0 <= lo <= hi <= 0xFFFF:
                raise ValueError(f"{self.name}: {label} must be 0 <= lo <= hi <= 65535")
        if self.run_state_every < 1:
            raise ValueError(f"{self.name}: run_state_every must be >= 1")
        if not 0 <= self.close_at < self.open_at <= self.units_max:
            raise ValueError(f"{self.name}: need 0 <= close_at < open_at <= units_max")

    def clamp(self, value: int, value_range: tuple[int, int]) -> int:
        lo, hi = value_range
        return max(lo, min(hi, int(value)))


#: Default profile: the documented EG2-4C2 map (docs/hardware.md), to be verified on an EG2-4B.
EG2_4C2 = ModbusGripperProfile(
    name="eg2-4c2",
    setpoint_start=1010,
    stop_register=1006,
    clear_error_register=1007,
    state_start=1060,
)

#: The EG2-4B1's framed protocol, after the public driver (commands, frame, ranges, status and
#: fault tables); scale, timing and the mapping's assumptions inferred (docs/hardware.md).
EG2_4B1 = FramedGripperProfile(
    name="eg2-4b1",
    fault_codes=EG2_4B1_FAULT_BITS,
    fault_bitmask=True,
    # The public driver waits 10 ms after a request before it reads the reply: the device answers
    # within that. The turnaround itself is unmeasured.
    turnaround_s=0.005,
)

#: Profiles by name, for command-line tools and configs.
PROFILES: Mapping[str, DeviceProfile] = MappingProxyType(
    {EG2_4C2.name: EG2_4C2, EG2_4B1.name: EG2_4B1}
)


def get_profile(name: str) -> DeviceProfile:
    """A profile by name, with an error that lists the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise KeyError(f"unknown gripper profile {name!r}; known: {sorted(PROFILES)}") from None
