"""``agpt-ports``: list the serial ports, and with ``--probe`` (or paths) ask each whether an EG2
gripper answers (either protocol) or a tactile board streams (:mod:`agpt.hardware.ports`)::

    agpt-ports                                  # list ports
    agpt-ports --probe                          # probe every listed port
    agpt-ports /dev/ttyUSB0 /dev/ttyUSB1 --slave-ids 1,2 --gripper-baud 115200,9600
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agpt.hardware.ports import PROBE_PROFILES, list_ports, probe
from agpt.hardware.profiles import get_profile


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="agpt-ports",
        description="List serial ports and probe them for an EG2 gripper and a tactile board.",
    )
    parser.add_argument("paths", nargs="*", help="ports to probe (default: all listed ports)")
    parser.add_argument("--probe", action="store_true", help="probe for a gripper and a board")
    parser.add_argument("--no-gripper", action="store_true")
    parser.add_argument("--no-tactile", action="store_true")
    parser.add_argument("--slave-ids", type=_ints, default=[1], help="comma list, default 1")
    parser.add_argument("--gripper-baud", type=_ints, default=[115200])
    parser.add_argument("--tactile-baud", type=_ints, default=[921600, 460800, 230400])
    parser.add_argument("--listen-s", type=float, default=0.3)
    parser.add_argument(
        "--profiles",
        default=",".join(p.name for p in PROBE_PROFILES),
        help="gripper profiles to try, in order (default: both protocols)",
    )
    args = parser.parse_args(argv)

    ports = list_ports()
    print(f"{len(ports)} serial port(s)")
    for p in ports:
        print(f"  {p.device:<20} {p.description}  [{p.hwid}]")
    if not (args.probe or args.paths):
        return 0
    report = probe(
        args.paths or None,
        gripper=not args.no_gripper,
        tactile=not args.no_tactile,
        slave_ids=args.slave_ids,
        gripper_baudrates=args.gripper_baud,
        tactile_baudrates=args.tactile_baud,
        listen_s=args.listen_s,
        profiles=[get_profile(name) for name in args.profiles.split(",") if name],
    )
    found = 0
    for b in report.boards:
        if b.found:
            found += 1
            print(
                f"tactile board on {b.port} @ {b.baudrate}: {b.frames} frames, "
                f"{b.rate_hz:.0f} Hz, {b.crc_errors} CRC errors"
            )
        else:
            print(f"no tactile board on {b.port} ({b.detail})")
    for g in report.grippers:
        if g.found:
            found += 1
            print(
                f"gripper on {g.port} @ {g.baudrate}, slave {g.slave_id}, profile {g.profile} "
                f"({g.protocol}): {g.detail}"
            )
        else:
            print(f"no gripper on {g.port} ({g.detail})")
    return 0 if found else 1


if __name__ == "__main__":
    sys.exit(main())
