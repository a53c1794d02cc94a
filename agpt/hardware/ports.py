"""List serial ports and probe them for an EG2 gripper and a tactile board (``agpt-ports``,
:mod:`agpt.cli.ports`).

:func:`list_ports` lists the ports pyserial finds; :func:`probe` asks each port (or the paths
given) whether a gripper answers -- in each protocol in turn: a Modbus read of the state block
(profile ``eg2-4c2``), then the EG2-4B1's run-state and force reads (profile ``eg2-4b1``) -- and
whether a tactile board streams valid frames, and reports what answered and in which protocol. A
probe only reads: it never writes a set-point, stop or clear register and never sends a motion
command.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from agpt.hardware.eg2 import EG2Config
from agpt.hardware.errors import HardwareError
from agpt.hardware.factory import open_gripper
from agpt.hardware.profiles import EG2_4B1, EG2_4C2, DeviceProfile
from agpt.hardware.tactile import DEFAULT_FORMAT, FrameFormat, FrameParser, open_serial


@dataclass(frozen=True, slots=True)
class PortInfo:
    device: str
    description: str = ""
    hwid: str = ""


@dataclass(slots=True)
class GripperProbe:
    port: str
    found: bool
    slave_id: int = 0
    baudrate: int = 0
    detail: str = ""  # state read, or the last error
    profile: str = ""  # the profile that answered ("eg2-4c2", "eg2-4b1")
    protocol: str = ""  # its protocol ("modbus-rtu", "eg2-framed")


@dataclass(slots=True)
class TactileProbe:
    port: str
    found: bool
    baudrate: int = 0
    frames: int = 0
    crc_errors: int = 0
    rate_hz: float = 0.0
    detail: str = ""


@dataclass(slots=True)
class ProbeReport:
    ports: list[PortInfo] = field(default_factory=list)
    grippers: list[GripperProbe] = field(default_factory=list)
    boards: list[TactileProbe] = field(default_factory=list)


def list_ports() -> list[PortInfo]:
    """Serial ports pyserial can see (USB adapters, on-board UARTs)."""
    from serial.tools import list_ports as lp

    return [PortInfo(p.device, p.description or "", p.hwid or "") for p in lp.comports()]


#: The protocols a probe tries, in order.
PROBE_PROFILES: tuple[DeviceProfile, ...] = (EG2_4C2, EG2_4B1)


def probe_gripper(
    port: str,
    slave_ids: Sequence[int] = (1,),
    baudrates: Sequence[int] = (115200,),
    profiles: Sequence[DeviceProfile] = PROBE_PROFILES,
    timeout_s: float = 0.1,
) -> GripperProbe:
    """Try one state read per (baud rate, slave id, profile); the first answer wins. Each
    profile's driver reads the state its own way (Modbus: one block read; EG2-4B1: the run state
    and the force read); a device ignores the other protocol's frames."""
    detail = "no answer"
    config = EG2Config(
        attempt_timeout_s=timeout_s,
        retries=1,
        call_budget_s=2.5 * timeout_s,
        connect_budget_s=2.5 * timeout_s,
        stop_on_disconnect=False,  # a probe must not move or stop anything
    )
    for baudrate in baudrates:
        for slave_id in slave_ids:
            for profile in profiles:
                try:
                    # connect() is one state read; stop_on_disconnect is off: nothing moves.
                    g = open_gripper(port, profile, slave_id, baudrate, config=config)
                except HardwareError as exc:
                    detail = f"{profile.name}: {type(exc).__name__}: {exc}"
                    continue
                state = getattr(g, "last_state", None)
                g.disconnect()
                return GripperProbe(
                    port, True, slave_id, baudrate, f"{state}", profile.name, profile.protocol
                )
    return GripperProbe(port, False, detail=detail)


def probe_tactile(
    port: str,
    baudrates: Sequence[int] = (921600, 460800, 230400),
    listen_s: float = 0.3,
    min_frames: int = 3,
    fmt: FrameFormat = DEFAULT_FORMAT,
) -> TactileProbe:
    """Listen on the port at each baud rate; found when ``min_frames`` valid frames arrive."""
    detail = "no valid frames"
    for baudrate in baudrates:
        try:
            ser = open_serial(port, baudrate, timeout_s=0.02, write_timeout_s=0.1)
        except HardwareError as exc:
            return TactileProbe(port, False, detail=str(exc))
        parser = FrameParser(fmt)
        t0 = time.monotonic()
        first_t = last_t = 0.0
        try:
            ser.reset_input_buffer()
            while time.monotonic() - t0 < listen_s:
                data = ser.read(max(1, ser.in_waiting))
                if data:
                    frames = parser.feed(data)
                    if frames:
                        now = time.monotonic()
                        if not first_t:
                            first_t = now
                        last_t = now
        except OSError as exc:
            detail = f"read failed: {exc}"
        finally:
            ser.close()
        s = parser.stats
        if s.frames >= min_frames:
            rate = (s.frames - 1) / (last_t - first_t) if last_t > first_t else 0.0
            return TactileProbe(port, True, baudrate, s.frames, s.crc_errors, rate, "")
        if s.bytes_in:
            detail = f"{s.bytes_in} bytes, {s.frames} frames, {s.crc_errors} CRC errors"
    return TactileProbe(port, False, detail=detail)


def probe(
    paths: Sequence[str] | None = None,
    gripper: bool = True,
    tactile: bool = True,
    slave_ids: Sequence[int] = (1,),
    gripper_baudrates: Sequence[int] = (115200,),
    tactile_baudrates: Sequence[int] = (921600, 460800, 230400),
    listen_s: float = 0.3,
    profiles: Sequence[DeviceProfile] = PROBE_PROFILES,
) -> ProbeReport:
    """Probe ``paths`` (default: every listed port). A port that is a board is not asked Modbus."""
    report = ProbeReport(ports=list_ports())
    targets = list(paths) if paths else [p.device for p in report.ports]
    for path in targets:
        board = probe_tactile(path, tactile_baudrates, listen_s) if tactile else None
        if board is not None:
            report.boards.append(board)
        if gripper and not (board is not None and board.found):
            report.grippers.append(probe_gripper(path, slave_ids, gripper_baudrates, profiles))
    return report
