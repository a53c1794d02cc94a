"""``agpt-emulate``: the MuJoCo simulator in real time behind the emulated gripper and tactile
board (:class:`agpt.rigs.sim_rig.SimRig`), until Ctrl-C; prints the pty paths and the controller
command to run in another terminal::

    agpt-emulate --object wine_bottle --pour 25
    python -m agpt.cli.emulate --object milk_bottle --pull 3 --links /tmp/agpt
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agpt.command_line import add_logging_args, add_profile_arg, command_logging, make_parser
from agpt.hardware.emulated.faults import FaultConfig
from agpt.hardware.profiles import EG2_4C2, FramedGripperProfile, get_profile
from agpt.rigs.config import RigConfig, RigStatus
from agpt.rigs.sim_rig import SimRig

log = logging.getLogger("agpt.cli.emulate")  # not __name__: "__main__" under python -m
#: How loud the rig's events are: an injected fault is a warning, a failed simulation an error.
_EVENT_LEVELS = {"fault": logging.WARNING, "error": logging.ERROR}


def _parser() -> argparse.ArgumentParser:
    p = make_parser(
        "agpt-emulate",
        "The MuJoCo simulator in real time behind an emulated EG2 gripper (Modbus RTU) "
        "and an emulated tactile board, on two pseudo-terminals: run agpt-controller --backend hw "
        "against it from another terminal.",
    )
    p.add_argument("--object", default="wine_bottle", help="object name in the catalog")
    p.add_argument("--objects", default="test", help="'test', 'train' or a catalog TOML file")
    p.add_argument("--seed", type=int, default=0, help="the simulated world's seed")
    p.add_argument("--pour", type=float, default=0.0, help="pour rate g/s after the lift (0: off)")
    p.add_argument("--pour-delay", type=float, default=1.0, help="s after the lift")
    p.add_argument("--pull", type=float, default=0.0, help="pull down with this force N (0: off)")
    p.add_argument("--pull-delay", type=float, default=1.0, help="s after the lift")
    p.add_argument("--lift-mm", type=float, default=50.0, help="arm lift height (mm)")
    p.add_argument("--steady-s", type=float, default=0.5, help="steady squeeze before the lift (s)")
    add_profile_arg(p, EG2_4C2.name, "gripper profile served")
    p.add_argument(
        "--slave-id", type=int, default=1, help="the emulated gripper's bus address (slave id)"
    )
    p.add_argument(
        "--arm",
        choices=("program", "link"),
        default="link",
        help="link: serve the arm link (a third pty; the printed command passes it as "
        "--arm-port) and let the controller move the arm; program: the rig plays a lab's arm "
        "program and lifts on its own once both pads squeeze 1 N with the opening steady",
    )
    f = p.add_argument_group("faults (times in seconds after the lift has arrived)")
    f.add_argument("--crc-p", type=float, default=0.0, help="bad-CRC rate on Modbus replies")
    f.add_argument(
        "--crc-burst",
        metavar="LEN,PERIOD",
        help="LEN bad replies every PERIOD replies (survived by a driver with retries >= LEN)",
    )
    f.add_argument("--silence-after", type=float, help="the tactile board goes silent")
    f.add_argument("--fault-code", type=int, help="device fault code to latch")
    f.add_argument("--fault-after", type=float, default=0.0, help="when to latch --fault-code")
    f.add_argument(
        "--crc-persistent-after", type=float, help="every Modbus reply corrupt from then"
    )
    o = p.add_argument_group("output")
    o.add_argument(
        "--links", type=Path, metavar="DIR", help="also make DIR/gripper and DIR/tactile symlinks"
    )
    o.add_argument(
        "--status-every",
        type=float,
        default=1.0,
        help="status line period (s; 0: off; the status lines are info diagnostics)",
    )
    o.add_argument(
        "--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)"
    )
    add_logging_args(p, default_level=logging.INFO)
    return p


def _burst(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--crc-burst wants LEN,PERIOD (two integers), got {text!r}") from None
    return a, b


def _make_links(directory: Path, rig: SimRig) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    links = []
    ports = [("gripper", rig.gripper_port), ("tactile", rig.tactile_port)]
    if rig.arm_port is not None:
        ports.append(("arm", rig.arm_port))
    for name, target in ports:
        link = directory / name
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        os.symlink(target, link)
        links.append(link)
    return links


def _format_status(s: RigStatus) -> str:
    return (
        f"t {s.sim_t_s:7.2f} s  {s.phase:<7}  opening {s.opening:4d}  force {s.force_n:5.1f} N  "
        f"pads {s.pad_force_n[0]:4.1f}/{s.pad_force_n[1]:4.1f} N  lift {s.lift_mm:4.1f} mm  "
        f"water {s.water_g:5.1f} g  {s.object_state}  {s.protocol} {s.gripper_requests} req / "
        f"{s.setpoint_writes} cmd  frames {s.tactile_frames}"
        + (f"  skipped {s.frames_skipped}" if s.frames_skipped else "")
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    with command_logging("agpt-emulate", args, default_level=logging.INFO):
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    try:
        burst_len, burst_period = _burst(args.crc_burst) if args.crc_burst else (0, 0)
        gripper_faults = FaultConfig(
            crc_corrupt_p=args.crc_p, crc_burst_len=burst_len, crc_burst_period=burst_period
        )
        config = RigConfig(
            object_name=args.object,
            objects=args.objects,
            seed=args.seed,
            lift_mm=args.lift_mm,
            steady_s=args.steady_s,
            pour_g_s=args.pour,
            pour_delay_s=args.pour_delay,
            pull_n=args.pull,
            pull_delay_s=args.pull_delay,
            arm=args.arm,
            profile=get_profile(args.profile),
            slave_id=args.slave_id,
        )
        rig = SimRig(config, gripper_faults=gripper_faults)
    except (ValueError, KeyError, OSError) as exc:
        log.error("error: %s", exc)
        return 2
    links: list[Path] = []
    # Ctrl-C and SIGTERM end the run cleanly (explicit handlers: a rig started in the background
    # by a non-interactive shell inherits SIGINT ignored, and `kill` sends SIGTERM). The handler
    # only sets a flag: taking a lock in a signal handler (Event.set) can deadlock the main thread.
    stopping: list[int] = []
    previous: list[tuple[signal.Signals, Any]] = []
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous.append((signum, signal.signal(signum, lambda n, f: stopping.append(n))))
    try:
        rig.start()
        if args.links is not None:
            links = _make_links(args.links, rig)
        gport, tport = (
            (str(links[0]), str(links[1])) if links else (rig.gripper_port, rig.tactile_port)
        )
        aport = str(links[2]) if len(links) > 2 else rig.arm_port
        arm_opt = f" --arm-port {aport}" if aport else ""
        p = config.profile
        force_n = rig.host_profile.max_force_n  # the simulated gripper's, not the profile's
        print(f"agpt-emulate: {config.object_name} ({rig.object_width_mm:g} mm) on the simulator")
        protocol = "EG2-4B1 framed" if isinstance(p, FramedGripperProfile) else "EG2 Modbus RTU"
        print(f"  gripper port: {rig.gripper_port}   ({protocol}, profile {p.name}, ", end="")
        print(f"slave {config.slave_id}, {p.baudrate} 8N1)")
        print(
            f"  force scale: {force_n:g} N at force 1000 (the simulated gripper; the profile's "
            f"{p.max_force_n:g} N is a placeholder), stroke {rig.host_profile.stroke_mm:g} mm"
        )
        if aport:
            print(f"  arm port: {rig.arm_port}   (arm link: the controller moves the arm)")
        else:
            print("  arm: the rig's arm program lifts once both pads squeeze 1 N, steady")
        print(f"  tactile port: {rig.tactile_port}   (tactile board, 921600 8N1, 160 Hz)")
        for link in links:
            print(f"  link: {link} -> {os.readlink(link)}")
        print("run the controller in another terminal:")
        print(
            f"  agpt-controller --backend hw --gripper-port {gport} --tactile-port {tport} "
            f"--profile {p.name} --max-force-n {force_n:g} --slave-id {config.slave_id} "
            f"--object-width-mm {rig.object_width_mm:g}{arm_opt}"
        )
        print("Ctrl-C to stop.", flush=True)
        t_start = time.monotonic()
        next_status = t_start + args.status_every
        printed = 0
        pending = {"silence": args.silence_after, "crc": args.crc_persistent_after}
        fault_after = args.fault_after if args.fault_code is not None else None
        while args.duration is None or time.monotonic() - t_start < args.duration:
            time.sleep(0.05)
            if stopping:
                break
            now = time.monotonic()
            lifted = rig.lifted_at_s
            if lifted is not None:
                if pending["silence"] is not None and now - lifted >= pending["silence"]:
                    rig.silence_tactile()
                    pending["silence"] = None
                if pending["crc"] is not None and now - lifted >= pending["crc"]:
                    rig.configure_gripper_link(crc_corrupt_p=1.0)
                    pending["crc"] = None
                if fault_after is not None and now - lifted >= fault_after:
                    rig.inject_device_fault(int(args.fault_code))
                    fault_after = None
            for ev in rig.events[printed:]:
                log.log(
                    _EVENT_LEVELS.get(ev.name, logging.INFO),
                    "[%7.2f s] %s: %s",
                    ev.sim_t_s,
                    ev.name,
                    ev.detail,
                )
            printed = len(rig.events)
            if rig.error is not None:
                break
            if args.status_every > 0 and now >= next_status:
                next_status = now + args.status_every
                log.info("%s", _format_status(rig.status()))
    except KeyboardInterrupt:
        pass
    finally:
        rig.close()
        for link in links:
            with contextlib.suppress(OSError):
                link.unlink()
        for signum, handler in previous:
            signal.signal(signum, handler)
    s = rig.slave.stats
    proto = rig.protocol_name
    injected = [
        f"{where} {kind} {n}"
        for where, inj in ((proto, rig.gripper_faults), ("tactile", rig.tactile_faults))
        for kind, n in inj.counts.items()
        if n
    ]
    print(
        f"agpt-emulate: stopped after {rig.frames} frames ({rig.frames_skipped} skipped, worst lag "
        f"{rig.max_lag_s * 1e3:.1f} ms); {proto} {s.requests} requests, {s.crc_errors} bad-CRC "
        f"requests; {rig.board.stats.frames_sent} tactile frames; faults injected: "
        + (", ".join(injected) or "none")
        + (
            f"; heaviest mass held {rig.max_mass_held_g:.1f} g (simulator truth)"
            if rig.max_mass_held_g is not None
            else ""
        ),
        flush=True,
    )
    if rig.error is not None:
        log.error("error: simulation stopped: %s", rig.error)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
