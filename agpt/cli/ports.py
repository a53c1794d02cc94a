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

from agpt.command_line import make_parser
from agpt.hardware.ports import PROBE_PROFILES, list_ports, probe
from agpt.hardware.profiles import PROFILES, get_profile
from agpt.suggest import did_you_mean


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def _profiles(text: str) -> list[str]:
    names = [n for n in text.split(",") if n]
    for name in names:
        if name not in PROFILES:
            raise argparse.ArgumentTypeError(
                f"unknown gripper profile {name!r}; {did_you_mean(name, sorted(PROFILES))}"
            )
    return names


def _parser() -> argparse.ArgumentParser:
    parser = make_parser(
        "agpt-ports",
        "List serial ports and probe them for an EG2 gripper and a tactile board.",
    )
    parser.add_argument("paths", nargs="*", help="ports to probe (default: all listed ports)")
    parser.add_argument("--probe", action="store_true", help="probe for a gripper and a board")
    parser.add_argument("--no-gripper", action="store_true", help="do not look for a gripper")
    parser.add_argument("--no-tactile", action="store_true", help="do not look for a board")
    parser.add_argument(
        "--slave-ids", type=_ints, default="1", help="gripper bus addresses to try, comma list"
    )
    parser.add_argument(
        "--gripper-baud", type=_ints, default="115200", help="gripper baud rates, comma list"
    )
    parser.add_argument(
        "--tactile-baud",
        type=_ints,
        default="921600,460800,230400",
        help="tactile board baud rates, comma list",
    )
    parser.add_argument(
        "--listen-s", type=float, default=0.3, help="how long to listen for frames per port (s)"
    )
    parser.add_argument(
        "--profiles",
        type=_profiles,
        default=",".join(p.name for p in PROBE_PROFILES),
        help="gripper profiles to try, in order, comma list (known: "
        f"{', '.join(sorted(PROFILES))})",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)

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
        profiles=[get_profile(name) for name in args.profiles],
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
